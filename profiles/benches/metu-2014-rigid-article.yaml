# The METU 2014 bench against a rigid test article: the thesis sized its valve so (the article's
# speed imposed, chapter 2), the base bench of the sizing study profiles/campaigns/thesis-sizing.yaml.
name: METU electro-hydraulic load simulator (2014), rigid test article
cylinder:
  piston_diameter_mm: 60
  rod_diameter_mm: 30
  stroke_mm: 200
  dead_length_mm: 15
  moving_mass_kg: 8            # 3 kg bare piston + 5 kg of adapters (closed-loop tests)
  viscous_friction_n_s_per_mm: 6.5
valve:
  rated_flow_l_min: 25         # Parker D1FPE50, per metering edge
  rated_drop_mpa: 3.5
  max_command_v: 10
  bandwidth_hz: 80
supply:
  pressure_mpa: 12
  tank_pressure_mpa: 0
fluid:
  bulk_modulus_mpa: 1300
spring:
  stiffness_n_per_mm: 1130     # two 565 N/mm die springs in parallel
controller:
  period_s: 0.001
  kp_v_per_n: 0.0065
test_article:
  model: rigid                 # follows its set-point whatever the force
io:                            # whole control periods the I/O path delays the loop (loadsim probe-target measures them)
  command_delay_ticks: 0       # controller's command to the valve; a UDP target answers a frame at its next tick: >= 1
  measurement_delay_ticks: 0   # sampling to the controller
