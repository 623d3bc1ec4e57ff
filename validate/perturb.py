"""`--perturb`: parameter sets with fields scaled (the drift checks' sensitivity runs)."""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

from tripteron_rps import InputError


def perturbed(params, perturbations):
    """`params` with fields scaled: ``{"ee_mass": 1.01, "upper.mass": 0.99}``.

    Raises:
        InputError: a field the parameters do not have, or one that is not a number.
    """
    for dotted, factor in perturbations.items():
        head, _, rest = dotted.partition(".")
        if head not in {f.name for f in dataclasses.fields(params)}:
            raise InputError(f"--perturb: {type(params).__name__} has no field {head!r}")
        value = getattr(params, head)
        if rest:
            if not dataclasses.is_dataclass(value):
                raise InputError(f"--perturb: {head!r} has no sub-fields")
            value = perturbed(value, {rest: factor})
        elif isinstance(value, bool) or not (isinstance(value, numbers.Real) or (
                isinstance(value, np.ndarray) and value.dtype.kind == "f")):
            raise InputError(f"--perturb: {head!r} is not a number")
        else:
            value = type(value)(value * factor) if np.ndim(value) == 0 else value * factor
        params = dataclasses.replace(params, **{head: value})
    return params
