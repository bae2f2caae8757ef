"""The driving domain (appendix A.2): a front car brakes hard on a dry or sleety highway.

The features and the rated reward need nothing extra; the scenario, its vehicles and its
observation need the ``highway`` extra (``pip install -e ".[highway]"``) and are imported on
first use, with an ImportError that says so when the extra is missing.
"""

from importlib import import_module

from eps_torchrl.envs.highway.features import (
    DEFAULT_RATINGS,
    FEATURES,
    FeatureScales,
    RatedReward,
    check_ratings,
    step_features,
)

_NEEDS_HIGHWAY = {
    "BrakingHighwayEnv": "scenario", "make_highway": "scenario", "ROADS": "scenario",
    "NumpyKinematics": "observation", "BrakingLeadVehicle": "vehicles", "FrictionVehicle": "vehicles",
}

__all__ = ["DEFAULT_RATINGS", "FEATURES", "FeatureScales", "RatedReward", "check_ratings", "step_features",
           *_NEEDS_HIGHWAY]


def __getattr__(name: str):
    if name not in _NEEDS_HIGHWAY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    try:
        import highway_env  # noqa: F401
    except ImportError as error:
        raise ImportError("the driving domain needs highway-env: pip install -e '.[highway]' "
                          "(highway-env==1.12.*)") from error
    return getattr(import_module(f"{__name__}.{_NEEDS_HIGHWAY[name]}"), name)
