# The identification experiments on the free-piston bench (spring pack uncoupled, the
# console configured with profiles/benches/metu-2014-free-piston.yaml): rest, then the
# open-loop valve chirp. Fit with `loadsim identify RECORD... --bench
# profiles/benches/metu-2014-free-piston.yaml --fit valve.bandwidth_hz,...`.
name: Bench identification, free piston
description: Rest and the open-loop valve chirp, the records that identify the valve and the piston's friction.
on_failure: stop
steps:
  - name: Rest
    profile_key: identification/rest
    criteria:
      - {metric: saturated_fraction, upper: 0}
  - name: Open-loop valve chirp
    profile_key: identification/valve-chirp-free-piston
    pause_before: true
    pause_message: "Check that the spring pack is uncoupled and the piston free to travel 30 mm."
