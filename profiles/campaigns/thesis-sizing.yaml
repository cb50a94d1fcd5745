# Sizing study of the thesis bench (issue 17's third "Done when" line): every combination of
# three valves, three cylinders and three supply pressures against the loading requirements of
# thesis Table 2-2 (1, 2.5, 5 and 7.5 kN at 10, 10, 6 and 4 Hz while the test article moves at
# 100 mm/s, both ways), on the thesis's own assumption of an imposed article speed (a rigid
# test article). A design passes when the feasibility check of every requirement holds.
#
# The thesis's design (25 l/min, 60/30 mm, 12 MPa) passes only the 1 kN requirement: 5 kN at
# 6 Hz needs about 267 mm/s where about 221 are available (229 without friction and inertia).
# The cost proxy adds the hydraulic power at the supply at 300 units per kW to the prices.
name: thesis sizing study
description: 3 valves x 3 cylinders x 3 supply pressures against thesis Table 2-2 (test article at 100 mm/s)
bench: ../benches/metu-2014-rigid-article.yaml
sizing:
  valves: valves.yaml
  cylinders:
    - {piston_diameter_mm: 50, rod_diameter_mm: 28, price: 900}
    - {piston_diameter_mm: 60, rod_diameter_mm: 30, price: 1000}
    - {piston_diameter_mm: 70, rod_diameter_mm: 36, price: 1150}
  grid:
    supply.pressure_mpa: [12, 16, 21]
  cost: {power_price_per_kw: 300}
profiles:
  - thesis/requirement-1kn-10hz-vd100
  - thesis/requirement-2p5kn-10hz-vd100
  - thesis/requirement-5kn-6hz-vd100
  - thesis/requirement-7p5kn-4hz-vd100
criteria:
  - {metric: feasibility_margin, lower: 0.0}
