"""The base of every configuration model: frozen, strict about unknown fields, SI units."""

from pydantic import BaseModel, ConfigDict


class FrozenModel(BaseModel):
    """A validated, immutable configuration record.

    A change builds a new record with ``model_copy(update=...)`` (or ``model_validate``) and the
    twin is reset with it; nothing is edited in place.
    """

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
