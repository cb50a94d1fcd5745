name: FMU (FMI 3.0) spring 300 N/mm, 5 mm at 2 Hz
description: >-
  The 300 N/mm spring of spring-300n-per-mm-2hz.yaml, here computed by an FMU (FMI 3.0
  co-simulation) that the worker steps every tick: the example spring-damper built from the
  C source in profiles/hil/fmu-src (`make fmu` writes profiles/hil/spring-damper-fmi3.fmu; see
  docs/virtual-loads.md). Its force is the FMU's F_n output on the measured motion.
mode: force
fade_in_s: 1
fade_out_s: 1
reference:
  - {type: hold, duration_s: 10, value: 0}
test_article:
  - {type: sine, duration_s: 10, amplitude: 5, freq_hz: 2}
virtual_load:
  model: fmu
  path: hil/spring-damper-fmi3.fmu
  inputs: {position_mm: x_mm, velocity_mm_s: v_mm_s, acceleration_mm_s2: a_mm_s2, time_s: t_s}
  outputs: {force_n: F_n}
  parameters: {k_n_per_mm: 300, c_n_s_per_mm: 0}
  max_force_n: 5000
