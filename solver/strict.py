"""The one base of every settings model: unknown fields and non-finite floats are errors."""

from pydantic import BaseModel, ConfigDict


class Strict(BaseModel):
    # Unknown fields are errors, not silently dropped: a typo in `--set`, a JSON body or a scene file must fail.
    # NaN and ±Infinity are refused in every float (JSON bodies and YAML files may carry them as literals).
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)
