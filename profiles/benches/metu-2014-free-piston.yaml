# The same bench for the open-loop model validation of thesis section 3.2:
# only the mounting parts on the piston (3 kg), spring pack uncoupled.
name: METU load simulator (2014), free piston
cylinder:
  piston_diameter_mm: 60
  rod_diameter_mm: 30
  stroke_mm: 200
  dead_length_mm: 15
  moving_mass_kg: 3
  viscous_friction_n_s_per_mm: 6.5
valve:
  rated_flow_l_min: 25
  rated_drop_mpa: 3.5
  max_command_v: 10
  bandwidth_hz: 80
supply:
  pressure_mpa: 12
  tank_pressure_mpa: 0
fluid:
  bulk_modulus_mpa: 1300
spring:
  coupled: false
controller:
  period_s: 0.001
  kp_v_per_n: 0.0065
test_article:
  model: rigid
