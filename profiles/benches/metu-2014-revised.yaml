# The load simulator of Akova (METU, 2014), revised against the thesis's chapter-5 measurements
# (issue 14 item 10; docs/thesis-comparison.md compares both). metu-2014.yaml stays the catalogue
# bench that other figures refer to; this file changes only the test article, for the reasons
# given beside each value. The hydraulics keep their catalogue values: a lower flow gain would
# raise the 5.1 disturbance errors further, but it would also lower the valve's top speed below
# the ~200 mm/s retraction the thesis observed (5.1) and saturate the F_d run at 6.5-7 Hz, where
# the thesis measured errors within +-200 N (Fig. 5-5, 5-7).
name: METU electro-hydraulic load simulator (2014), revised
cylinder:
  piston_diameter_mm: 60       # Table 3-1
  rod_diameter_mm: 30          # Table 3-1
  stroke_mm: 200               # Table 3-1
  dead_length_mm: 15           # Appendix E
  moving_mass_kg: 8            # Appendix E: 3 kg bare piston + 5 kg of adapters (closed-loop tests)
  viscous_friction_n_s_per_mm: 6.5   # Appendix E
valve:
  rated_flow_l_min: 25         # Parker D1FPE50, per metering edge (section 2.3)
  rated_drop_mpa: 3.5          # section 2.3
  max_command_v: 10            # section 2.3
  bandwidth_hz: 80             # Appendix E: T_a = 1/(2 pi 80 Hz)
supply:
  pressure_mpa: 12             # Table 3-1
  tank_pressure_mpa: 0
fluid:
  bulk_modulus_mpa: 1300       # Appendix E
spring:
  stiffness_n_per_mm: 1130     # section 3.1: two 565 N/mm die springs in parallel
controller:
  period_s: 0.001              # section 4.4: 1 kHz
  kp_v_per_n: 0.0065           # section 4.2
test_article:
  # The drive under test is a position servo (chapter 5: "the actuator under test is requested to
  # apply a disturbance position chirp"), not the passive spring-damper of the catalogue bench.
  model: active
  # 5.1, Fig. 5-1: it held its 5 mm amplitude against force errors up to ~1.2 kN, so its loop is
  # stiff: 0.2 mm/kN yields 0.24 mm there, in quadrature with the motion (amplitude within 0.2 %).
  # The choice weighs 5.1 against 5.2: 0.1-0.3 mm/kN all put the 4 Hz error within 15 % and the
  # 10 Hz tracking phase within 1 deg of -6 deg (Fig. 5-14); 0.5 mm/kN gives the measured 10 Hz
  # gain (0.65 against 0.7 dB) but the 4 Hz error 15.1 % low; 1 mm/kN (what the ~100 mm/s under
  # 5.3's 3 kN at 5 Hz would need if the yield were linear) puts the 3 kN phase at -8 deg against
  # -2.1. 5.3's large-load speeds come from its valve's flow falling with load pressure, which this
  # linear compliance does not model (docs/thesis-comparison.md reports the difference).
  compliance_mm_per_kn: 0.2
  # Not stated in the thesis: a corner of 100 1/s (16 Hz) keeps the loop well above the 7 Hz sweep;
  # the 5.1 errors and the 5.2-5.3 phases move by under 1 % and 0.2 deg for gains of 50-300 1/s.
  position_gain_1_s: 100
  # The chirp was followed without lag (Fig. 5-1): full velocity feedforward.
  velocity_feedforward: 1.0
  # 5.1: "the maximum velocity of the disturbance is about 219 mm/s when the frequency of x_d is
  # 7 Hz", still on its 5 mm: its valve saturates above that.
  rate_limit_mm_s: 230
io:
  command_delay_ticks: 0       # the thesis's xPC target: sensors and valve in the same tick (section 4.4)
  measurement_delay_ticks: 0
