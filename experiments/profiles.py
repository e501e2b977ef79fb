"""The navigation profiles an experiment compares: the command's configuration (its file's
fields, its budget) with each profile chosen in turn, as a scenario file choosing it would.

``paper`` is the paper's method only (eqs. 2–9 as printed, Q and R from the sensors'
specifications, the lateral nail correction); ``extended`` the twin's additions to it. The
conventional mode reads neither (no filter in use, no nails), so one conventional run serves
both profiles.
"""

from experiments.configfile import build_config
from experiments.output import Context
from twin import TwinConfig

#: How each profile's improved mode is named in tables and figures.
IMPROVED_LABEL = {"paper": "improved, paper", "extended": "improved, extended"}


def with_profile(ctx: Context, profile: str) -> TwinConfig:
    """The command's configuration with ``profile`` chosen."""
    if profile == ctx.config.profile:
        return ctx.config
    return build_config({**ctx.overrides, "profile": profile}, source="--profile")


def improved_label(profile: str) -> str:
    return IMPROVED_LABEL.get(profile, f"improved, {profile}")
