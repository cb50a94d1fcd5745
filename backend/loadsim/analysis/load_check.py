"""Feasibility of a profile with its virtual load: the valve's needs along the motion the test
article will have under the load, as the bench renders it.

The load's force depends on the article's motion and the article yields to that force, so the
planned set-point alone misjudges both (a 300 N/mm spring at 8 Hz renders about 254 N/mm, and
the piston must then travel more). The check therefore runs the profile's noise-free prediction
(the one control path) and judges its measured force and load-piston speed against the valve's
saturation curves, with the instants where they are exceeded. When the article's motion comes
from outside, the load's ``motion_envelope`` replaces the planned set-point by its sine.
"""

from __future__ import annotations

from loadsim.analysis.predict import predict
from loadsim.physics.bench import BenchConfig
from loadsim.physics.saturation import Feasibility, check_load_clamp, check_piston_locus, check_profile
from loadsim.profiles import COMPILED_MODELS, Profile, SineSegment

__all__ = ["check_with_load", "enveloped"]


def check_with_load(bench: BenchConfig, profile: Profile, margin_fraction: float = 0.0, external=None) -> Feasibility:
    """:func:`~loadsim.physics.saturation.check_profile` for a profile without a virtual load; with
    one, the locus of its noise-free prediction (on the envelope's motion when the load has one).
    A load that is not compiled is predicted through ``external``, its opened evaluator
    (:func:`loadsim.runtime.external_load.open_external`); without one (a stream, not known
    before it runs) the profile's own reference is checked. ConfigError for an open-loop profile
    or a load clamped at or above the force interlock."""
    if profile.virtual_load is None or profile.mode != "force":
        return check_profile(bench, profile, margin_fraction)
    check_load_clamp(profile, bench.interlocks.force_limit_n)
    if profile.virtual_load.model not in COMPILED_MODELS and external is None:
        return check_profile(bench, profile.model_copy(update={"virtual_load": None}), margin_fraction)
    record = predict(bench.without_sensor_noise(), enveloped(profile), external)
    return check_piston_locus(
        bench, record.channel("time_s"), record.channel("force_n"), record.channel("load_velocity_mm_s"), margin_fraction
    )


def enveloped(profile: Profile) -> Profile:
    """``profile`` with its test article moving along its load's motion envelope (a sine over the
    whole profile, under its fades), or ``profile`` itself without an envelope."""
    envelope = None if profile.virtual_load is None else profile.virtual_load.motion_envelope
    if envelope is None:
        return profile
    amplitude_mm, freq_hz = envelope.sine()
    sine = SineSegment(duration_s=profile.duration_s, amplitude=amplitude_mm, freq_hz=freq_hz)
    return profile.model_copy(update={"test_article": [sine]})
