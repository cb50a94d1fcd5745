# The thesis's loading tests as one battery (M.Sc. thesis Akova 2014, chapter 5): three 10 s
# sines against the compliant test article. Criteria, per step: RMS tracking error at most
# 8 % of the amplitude, the valve saturated at most 1 % of the time, and a peak force of at
# least 90 % of the amplitude. On the shipped bench the 7.5 kN and the 10 kN sines exceed the
# valve's flow limit (`loadsim check` says so), so they run with allow_saturation and fail on
# saturated_fraction: the plan's verdict is fail, with the measured values in the report.
# Run it with: loadsim plan run profiles/plans/thesis-loading.yaml --server URL --token T
name: Thesis loading battery
description: Loading at 3 kN / 5 Hz, 7.5 kN / 1 Hz and 10 kN / 1 Hz, graded on tracking and saturation.
on_failure: continue
steps:
  - name: Loading 3 kN at 5 Hz
    profile_key: thesis/loading-3kn-5hz
    criteria:
      - {metric: rms_error_n, upper: 240}
      - {metric: saturated_fraction, upper: 0.01}
      - {metric: peak_force_n, lower: 2700}
  - name: Loading 7.5 kN at 1 Hz
    profile_key: thesis/loading-7p5kn-1hz
    allow_saturation: true
    criteria:
      - {metric: rms_error_n, upper: 600}
      - {metric: saturated_fraction, upper: 0.01}
      - {metric: peak_force_n, lower: 6750}
  - name: Loading 10 kN at 1 Hz
    profile_key: thesis/loading-10kn-1hz
    allow_saturation: true
    criteria:
      - {metric: rms_error_n, upper: 800}
      - {metric: saturated_fraction, upper: 0.01}
      - {metric: peak_force_n, lower: 9000}
