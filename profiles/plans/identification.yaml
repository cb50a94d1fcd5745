# The identification experiments on the loaded bench (spring pack coupled, test article
# mounted), in order: rest, force sweep against the held article, article motion sweep.
# Each step must stay off the valve's limits: a saturated record identifies the limit, not the
# model. Fit the records with `loadsim identify RECORD... --fit KEY,...`; each profile's
# `informs` lists the bench keys it informs. The open-loop valve experiment runs on the
# free-piston bench: profiles/plans/identification-free-piston.yaml.
name: Bench identification
description: Rest, closed-loop force sweep and test-article motion sweep, the records a model fit of the loaded bench needs.
on_failure: stop
steps:
  - name: Rest
    profile_key: identification/rest
    criteria:
      - {metric: saturated_fraction, upper: 0}
  - name: Force sweep, held test article
    profile_key: identification/force-sweep-held-article
    criteria:
      - {metric: saturated_fraction, upper: 0}
  - name: Test-article motion sweep
    profile_key: identification/article-motion-sweep
    criteria:
      - {metric: saturated_fraction, upper: 0}
