"""Build the estimator a run uses (the robot's believed geometry, a filter tuned to the scenario's sensors)."""

from __future__ import annotations

import estimators as _estimators


def filter_options(scenario) -> dict:
    """Noise options for a filter (``ekf``/``ukf``) from the scenario's sensors (the depth filter's tuning)."""
    return {"velocity_noise_std": tuple(scenario.robot.encoders.velocity_noise_std),
            "delay_fraction": scenario.robot.encoders.delay_fraction,
            "period_jitter_std": scenario.run.sample_period_jitter,
            # a noise-free camera still needs R > 0: 0.1 px
            "feature_noise_px": scenario.robot.camera.feature_noise_px or 0.1,
            "pixels_per_unit": scenario.robot.pixels_per_unit}


def create_estimator(scenario, name: str, **options):
    """The estimator ``name`` as a run of ``scenario`` uses it: the robot's model geometry
    (:meth:`Scenario.model_geometry`: truth plus calibration errors); a filter (declaring
    ``provides_covariance``) tuned to the scenario's sensors and, if it ``learns_depth`` under
    ``depth = "ekf"``, started from ``depth_guess``. ``options`` override any of these."""
    spec = _estimators.spec(name)
    model, f_model = scenario.model_geometry()
    defaults = {"geometry": model, "f": f_model}
    caps = spec.capabilities
    if caps.provides_covariance:
        defaults.update(filter_options(scenario))
    if scenario.controller.depth.learns and caps.learns_depth:
        defaults["depth_guess"] = scenario.controller.depth_guess
    return spec.create(**{**defaults, **options})
