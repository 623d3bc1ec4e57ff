"""Parameter files (`models/<mech>/<mech>.yaml`) loaded into frozen, self-checking dataclasses.

Each yaml entry is a mapping ``{value, unit, source}``; the unit is checked against the one the
code expects, so a file in other units fails loudly instead of silently scaling the physics.
All values are SI (m, kg, s, N); arrays are read-only float64.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import InputError, shown
from .files import load_yaml

# models/: installed, the package data `tripteron_rps/models/` of the wheel; else the checkout's
_PACKAGE = Path(__file__).resolve().parent
MODELS_DIR = next((d for d in (_PACKAGE / "models", _PACKAGE.parent / "models") if d.is_dir()),
                  _PACKAGE.parent / "models")
MAX_GRAVITY = 1e3  # [m/s^2] largest gravity magnitude accepted (about 100 g)


def _array(values, shape):
    arr = np.array(values, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"expected shape {shape}, got {arr.shape}")
    arr.setflags(write=False)
    return arr


def _positive(name, value):
    if not np.all(np.isfinite(value)) or not np.all(np.asarray(value) > 0.0):
        raise ValueError(f"{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class LinkParams:
    """A Tripteron link (upper or lower) of every limb.

    Attributes:
        length: Joint-to-joint length [m].
        mass: Mass [kg].
        com_ratio: CoM at ``com_ratio * length`` from the proximal joint [-], in [0, 1].
        inertia_com: Principal moments about the CoM [kg m^2], shape (3,), in the axes
            (link axis, rail axis, link axis x rail axis).
    """

    length: float
    mass: float
    com_ratio: float
    inertia_com: np.ndarray
    name: str = ""

    def __post_init__(self):
        _positive(f"{self.name}.length", self.length)
        _positive(f"{self.name}.mass", self.mass)
        _positive(f"{self.name}.inertia_com", self.inertia_com)
        if not 0.0 <= self.com_ratio <= 1.0:
            raise ValueError(f"com_ratio must lie in [0, 1], got {self.com_ratio}")


@dataclass(frozen=True)
class TripteronLimb:
    """One PRRR limb: rail axis, rail base point, EE-joint offset and elbow branch.

    Attributes:
        name: ``x``, ``y`` or ``z``.
        axis: Unit rail axis e_i in the world frame, shape (3,).
        b: Rail base point b_i in the world frame [m], shape (3,).
        c: Offset c_i from the EE joint to the EE reference point r [m], shape (3,)
            (the EE joint is at r - c_i).
        elbow_sign: +1 turns the upper link from the R1-to-EE-joint line by +acos about +e_i,
            -1 by -acos.
    """

    name: str
    axis: np.ndarray
    b: np.ndarray
    c: np.ndarray
    elbow_sign: int

    def __post_init__(self):
        if abs(np.linalg.norm(self.axis) - 1.0) > 1e-12:
            raise ValueError(f"limb {self.name}: rail axis must be a unit vector, got {self.axis}")
        if abs(float(self.c @ self.axis)) > 1e-12:
            raise ValueError(f"limb {self.name}: c must be normal to the rail axis")
        if self.elbow_sign not in (1, -1):
            raise ValueError(f"limb {self.name}: elbow_sign must be +1 or -1")


@dataclass(frozen=True)
class TripteronParams:
    """Every parameter of the Tripteron (models/tripteron/tripteron.yaml: paper Table 1 corrected).

    Attributes:
        limbs: The x, y, z limbs, in that order.
        upper: Upper links (slider revolute R1 to elbow R2).
        lower: Lower links (elbow R2 to the EE joint).
        slider_mass: [kg], CoM at R1.
        slider_inertia: Diagonal inertia in world axes [kg m^2], shape (3,).
        ee_mass: [kg], CoM at r.
        ee_inertia: Diagonal inertia in world axes [kg m^2], shape (3,).
        gravity: Magnitude of the gravitational acceleration along -z [m/s^2].
        singular_tol: Singularity threshold on each limb's sigma_min / sigma_max
            (`tripteron.kinematics.singularity_measure`) [-], in (0, 1).
        source: The yaml file.
    """

    limbs: tuple
    upper: LinkParams
    lower: LinkParams
    slider_mass: float
    slider_inertia: np.ndarray
    ee_mass: float
    ee_inertia: np.ndarray
    gravity: float
    singular_tol: float
    source: str = ""
    mechanism: str = "tripteron"

    def __post_init__(self):
        if [limb.name for limb in self.limbs] != ["x", "y", "z"]:
            raise ValueError("limbs must be x, y, z in that order")
        axes = np.array([limb.axis for limb in self.limbs])
        if np.abs(axes @ axes.T - np.eye(3)).max() > 1e-12:
            raise ValueError("rail axes must be orthonormal")
        for name in ("slider_mass", "ee_mass", "slider_inertia", "ee_inertia"):
            _positive(name, getattr(self, name))
        _check_singular_tol(self.singular_tol)
        _check_gravity(self.gravity)

    def with_gravity(self, g):
        """Return a copy with gravity magnitude `g` [m/s^2]."""
        return dataclasses.replace(self, gravity=_check_gravity(g))


@dataclass(frozen=True)
class RpsLegLink:
    """A 3-RPS leg link (lower: links 2, 4, 6; upper: 3, 5, 7), axisymmetric about the leg axis.

    Attributes:
        length: [m].
        mass: [kg].
        com_distance: Lower leg: CoM distance from A_k along the leg axis; upper leg: CoM
            distance below the ball B_k along the leg axis [m].
        inertia_axial: Moment about the leg axis through the CoM [kg m^2].
        inertia_transverse: Moment about any axis normal to the leg through the CoM [kg m^2].
        inertia_given: The yaml's principal moments about the stated point (lower: A_k in
            (leg axis, normal, revolute axis); upper: its lower end in (revolute axis, normal,
            leg axis)) [kg m^2], shape (3,).
    """

    length: float
    mass: float
    com_distance: float
    inertia_axial: float
    inertia_transverse: float
    inertia_given: np.ndarray
    name: str = ""

    def __post_init__(self):
        if not 0.0 < self.com_distance <= self.length:
            raise ValueError(f"{self.name}: com_distance {self.com_distance} m must lie in "
                             f"(0, length = {self.length} m]")
        for name in ("length", "mass", "inertia_axial", "inertia_transverse"):
            _positive(f"{self.name}.{name}", getattr(self, name))


@dataclass(frozen=True)
class RpsParams:
    """Every parameter of the 3-RPS. Leg k = 1, 2, 3 at `leg_angles[k-1]`.

    Attributes:
        leg_angles: alpha_k [rad], shape (3,).
        base_radius: r_b [m]; A_k = r_b (cos alpha_k, sin alpha_k, 0).
        platform_radius: r_p [m]; B_k = r_p (cos alpha_k, sin alpha_k, 0) in the platform frame.
        home_leg_length: d0 [m], the level home pose.
        lower: Lower legs (from A_k, revolute).
        upper: Upper legs (prismatic, top end at the ball).
        platform_mass: [kg], CoM at the centroid.
        platform_inertia_com: Diagonal inertia about the centroid, platform axes [kg m^2],
            shape (3,).
        platform_inertia_ball1: The yaml's value about B_1 (x toward the centroid, z normal),
            shape (3,).
        gravity: Magnitude along -z [m/s^2].
        singular_tol: Singularity threshold on sigma_min / sigma_max of the platform's closure
            Jacobian (`rps.kinematics.singularity_measure`) [-], in (0, 1).
        source: The yaml file.
    """

    leg_angles: np.ndarray
    base_radius: float
    platform_radius: float
    home_leg_length: float
    lower: RpsLegLink
    upper: RpsLegLink
    platform_mass: float
    platform_inertia_com: np.ndarray
    platform_inertia_ball1: np.ndarray
    gravity: float
    singular_tol: float
    source: str = ""
    mechanism: str = "rps"

    def __post_init__(self):
        for name in ("base_radius", "platform_radius", "home_leg_length", "platform_mass",
                     "platform_inertia_com"):
            _positive(name, getattr(self, name))
        _check_singular_tol(self.singular_tol)
        if not self.upper.length < self.home_leg_length <= self.upper.length + self.lower.length:
            raise ValueError("home leg length must lie in (L_upper, L_lower + L_upper]")
        if self.base_radius <= self.platform_radius - self.home_leg_length:
            raise ValueError("the home pose cannot be assembled")
        _check_gravity(self.gravity)

    @property
    def base_points(self):
        """A_k in the world frame [m], shape (3, 3), row k-1 for leg k."""
        return self.base_radius * _circle(self.leg_angles)

    @property
    def platform_points(self):
        """B_k in the platform frame [m], shape (3, 3), row k-1 for leg k."""
        return self.platform_radius * _circle(self.leg_angles)

    @property
    def revolute_axes(self):
        """Unit axes of the base revolutes, tangent to the base circle, shape (3, 3)."""
        a = self.leg_angles
        return np.stack([-np.sin(a), np.cos(a), np.zeros(3)], axis=1)

    def with_gravity(self, g):
        """Return a copy with gravity magnitude `g` [m/s^2]."""
        return dataclasses.replace(self, gravity=_check_gravity(g))


def _circle(angles):
    return np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=1)


def _check_singular_tol(tol):
    """A singularity threshold on a ratio of singular values lies in (0, 1)."""
    if not 0.0 < tol < 1.0:
        raise ValueError(f"singular_tol must lie in (0, 1), got {tol}")


def _check_gravity(g):
    g = float(g)
    if not 0.0 <= g <= MAX_GRAVITY:
        raise ValueError(f"gravity must be a magnitude in [0, {MAX_GRAVITY:g}] m/s^2, got {g}")
    return g


class _Reader:
    """Reads ``{value, unit, source}`` entries of one yaml file, naming the key path in errors."""

    def __init__(self, data, path):
        self.data = data
        self.path = path

    def get(self, keys, unit, shape=None):
        node = self.data
        for key in keys.split("."):
            if not isinstance(node, dict) or key not in node:
                raise InputError(f"missing parameter '{keys}'", file=self.path)
            node = node[key]
        if not isinstance(node, dict) or "value" not in node:
            raise InputError(f"parameter '{keys}' must be a mapping with value, unit, source",
                             file=self.path)
        if node.get("unit") != unit:
            raise InputError(f"parameter '{keys}' must be in {unit!r}, got {node.get('unit')!r}",
                             file=self.path)
        if "source" not in node:
            raise InputError(f"parameter '{keys}' has no source", file=self.path)
        value = node["value"]
        if shape is None:
            return _real(keys, value, self.path)
        if not isinstance(value, list) or len(value) != shape[0]:
            raise InputError(f"parameter '{keys}' must be a list of {shape[0]} numbers, got "
                             f"{shown(value)}", file=self.path)
        return _array([_real(keys, v, self.path) for v in value], shape)

    def choice(self, keys, unit, allowed):
        """A discrete parameter: exactly one of `allowed` (``1.9`` is not ``1``)."""
        value = self.get(keys, unit)
        if value not in allowed:
            raise InputError(f"parameter '{keys}' must be one of "
                             f"{', '.join(map(str, allowed))}, got {value:g}", file=self.path)
        return allowed[allowed.index(value)]


def _real(keys, value, path):
    """`value` as a float if it is a finite real number (not a boolean, not a string)."""
    if not isinstance(value, bool) and isinstance(value, int | float):
        try:
            if np.isfinite(float(value)):
                return float(value)
        except OverflowError:  # an integer beyond float range
            pass
    raise InputError(f"parameter '{keys}' must be a finite number, got {shown(value)}",
                     file=path)


def _tripteron(r):
    limbs = tuple(
        TripteronLimb(
            name=name,
            axis=r.get(f"limbs.{name}.axis", "-", (3,)),
            b=r.get(f"limbs.{name}.b", "m", (3,)),
            c=r.get(f"limbs.{name}.c", "m", (3,)),
            elbow_sign=r.choice(f"limbs.{name}.elbow_sign", "-", (1, -1)),
        )
        for name in ("x", "y", "z")
    )

    def link(key):
        return LinkParams(
            length=r.get(f"{key}.length", "m"),
            mass=r.get(f"{key}.mass", "kg"),
            com_ratio=r.get(f"{key}.com_ratio", "-"),
            inertia_com=r.get(f"{key}.inertia_com", "kg m^2", (3,)),
            name=key,
        )

    return TripteronParams(
        limbs=limbs,
        upper=link("upper_link"),
        lower=link("lower_link"),
        slider_mass=r.get("slider.mass", "kg"),
        slider_inertia=r.get("slider.inertia", "kg m^2", (3,)),
        ee_mass=r.get("end_effector.mass", "kg"),
        ee_inertia=r.get("end_effector.inertia", "kg m^2", (3,)),
        gravity=r.get("gravity", "m/s^2"),
        singular_tol=r.get("singular_tol", "-"),
        source=str(r.path),
    )


def _rps(r):
    lower_given = r.get("lower_leg.inertia", "kg m^2", (3,))
    upper_given = r.get("upper_leg.inertia", "kg m^2", (3,))
    m_l, d_l = r.get("lower_leg.mass", "kg"), r.get("lower_leg.com_distance", "m")
    m_u, len_u = r.get("upper_leg.mass", "kg"), r.get("upper_leg.length", "m")
    d_u = r.get("upper_leg.com_distance", "m")
    # Parallel-axis theorem: lower leg given about A_k (CoM d_l away on the leg axis), axes
    # (leg, normal, revolute); upper leg about its lower end (CoM len_u - d_u away), axes
    # (revolute, normal, leg).
    lower = RpsLegLink(
        length=r.get("lower_leg.length", "m"), mass=m_l, com_distance=d_l,
        inertia_axial=lower_given[0], inertia_transverse=lower_given[1] - m_l * d_l**2,
        inertia_given=lower_given, name="lower_leg",
    )
    if abs(lower_given[1] - lower_given[2]) > 1e-15 or abs(upper_given[0] - upper_given[1]) > 1e-15:
        raise InputError("leg inertias must be axisymmetric about the leg axis", file=r.path)
    upper = RpsLegLink(
        length=len_u, mass=m_u, com_distance=d_u,
        inertia_axial=upper_given[2], inertia_transverse=upper_given[0] - m_u * (len_u - d_u) ** 2,
        inertia_given=upper_given, name="upper_leg",
    )
    m_p, r_p = r.get("platform.mass", "kg"), r.get("geometry.platform_radius", "m")
    ball1 = r.get("platform.inertia", "kg m^2", (3,))
    # B_1 lies r_p from the centroid along the ball-1 frame's x axis.
    inertia_com = _array(ball1 - m_p * r_p**2 * np.array([0.0, 1.0, 1.0]), (3,))
    return RpsParams(
        leg_angles=_array(np.deg2rad(r.get("geometry.leg_angles", "deg", (3,))), (3,)),
        base_radius=r.get("geometry.base_radius", "m"),
        platform_radius=r_p,
        home_leg_length=r.get("geometry.home_leg_length", "m"),
        lower=lower,
        upper=upper,
        platform_mass=m_p,
        platform_inertia_com=inertia_com,
        platform_inertia_ball1=ball1,
        gravity=r.get("gravity", "m/s^2"),
        singular_tol=r.get("singular_tol", "-"),
        source=str(r.path),
    )


_BUILDERS = {"tripteron": _tripteron, "rps": _rps}


def param_file(mechanism):
    """The parameter file of a paper's mechanism: ``models/<mechanism>/<mechanism>.yaml``."""
    return MODELS_DIR / mechanism / f"{mechanism}.yaml"


def load_params(name_or_path):
    """Load a parameter file.

    Args:
        name_or_path: ``"tripteron"``, ``"rps"`` (`param_file`: ``models/<name>/<name>.yaml``)
            or a path to a yaml file.

    Returns:
        TripteronParams or RpsParams, by the file's ``mechanism`` key.

    Raises:
        InputError: missing file, malformed yaml, missing entry, wrong unit or a nonsensical value.
    """
    path = Path(name_or_path)
    if str(name_or_path) in _BUILDERS:
        path = param_file(str(name_or_path))
    data = load_yaml(path)
    mechanism = data.get("mechanism") if isinstance(data, dict) else None
    if not isinstance(mechanism, str) or mechanism not in _BUILDERS:
        raise InputError("parameter file must set mechanism: tripteron or rps", file=path)
    try:
        with np.errstate(all="ignore"):  # every derived value is checked for finiteness
            return _BUILDERS[mechanism](_Reader(data, path))
    except (ValueError, TypeError, ArithmeticError) as exc:
        raise InputError(f"invalid parameters: {exc}", file=path) from None
