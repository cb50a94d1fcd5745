# Monte Carlo tolerance study of the thesis bench (issue 17's first "Done when" line):
# supply pressure within ±5 %, the valve's rated flow (its flow gain) within ±10 % and the
# spring pack within ±10 %, each uniform over its tolerance band (all that a data sheet's
# "±x %" says), against a profile near the valve's edge and one well inside it.
#
# The criterion is the closed-loop prediction's own: the valve command never reaches its
# limit. At nominal values the 6 kN profile passes the feasibility check by +0.4 % but its
# prediction already touches the limit for 0.2 % of the ticks (the controller's transients
# ask a little more than the steady locus), so only benches somewhat faster than nominal
# pass: 1000 samples gave a pass probability of 0.29 (95 % CI 0.26 .. 0.32), well inside
# (0, 1), where the feasibility verdict alone (margin >= 0) holds on about half of them.
# The 3 kN 5 Hz profile (margin about +24 %) passed on every sample.
#
# The same tolerances serve the profile check (`loadsim check PROFILE --tolerances
# thesis-tolerance`, or `tolerances: {campaign: thesis-tolerance}` in POST /profiles/check):
# on 300 benches the 6 kN profile is feasible on 50 % (95 % CI 44 .. 56 %), the flow gain
# mattering most, and the 3 kN 5 Hz one on all.
name: thesis tolerance study
description: supply ±5 %, flow gain ±10 %, spring ±10 % on the METU 2014 bench; 6 kN 1 Hz beside 3 kN 5 Hz
parameters:
  supply.pressure_mpa: {distribution: uniform, tolerance: ±5 %}
  valve.rated_flow_l_min: {distribution: uniform, tolerance: ±10 %}
  spring.stiffness_n_per_mm: {distribution: uniform, tolerance: ±10 %}
seed: 2014
samples: 1000
profiles:
  - thesis/loading-6kn-1hz
  - thesis/loading-3kn-5hz
criteria:
  - {metric: saturated_fraction, upper: 0.0}
budget:
  max_samples: 100000
  max_wall_s: 3600
