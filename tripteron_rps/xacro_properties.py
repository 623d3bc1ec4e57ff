"""Numeric ``<xacro:property>`` values of a xacro file: the parameters of a mechanism folder.

The project's own test mechanisms (``models/fourbar_planar``, ``rsur_spatial``,
``rssr_spatial``) keep their parameters as plain-number xacro properties, each with its unit
and source in a comment, so that the tree and the analytical model read one source.
Properties whose value is an expression (``${...}``) or not a number are derived inside the
xacro and are not returned.
"""

from __future__ import annotations

import math
import pathlib
import xml.etree.ElementTree as ET

from tripteron_rps.errors import InputError

XACRO_NS = "http://www.ros.org/wiki/xacro"


def numeric_properties(path: str | pathlib.Path) -> dict[str, float]:
    """Read the plain-number properties of a xacro file.

    Args:
        path: the ``.urdf.xacro`` file.

    Returns:
        property name -> value (float, in the unit its comment states).

    Raises:
        InputError: the file cannot be read or parsed, or a property is defined twice.
    """
    path = pathlib.Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"cannot read the xacro properties: {exc}", file=path) from None
    values: dict[str, float] = {}
    for element in root.iter(f"{{{XACRO_NS}}}property"):
        name, text = element.get("name"), element.get("value")
        if name is None or text is None:
            continue
        try:
            value = float(text)
        except ValueError:
            continue
        if name in values:
            raise InputError(f"xacro property {name!r} is defined twice", file=path)
        if not math.isfinite(value):
            raise InputError(f"xacro property {name!r} is not finite: {text}", file=path)
        values[name] = value
    return values
