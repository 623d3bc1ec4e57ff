"""The two papers' mechanisms in Pinocchio: the generated URDF tree, closure frames, constraints.

`pinocchio_system(params, variant)` builds the tree of `modelgen.urdf_string` with the closure
frames of `modelgen.closures` and one `RigidConstraintModel` per closure (the engines' and the
forward checks' common start).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from tripteron_rps.engines.modelgen import closures, urdf_string


@dataclass
class PinocchioSystem:
    """A mechanism in Pinocchio: the URDF tree, the closure frames and constraint models.

    Attributes:
        model: `pinocchio.Model` of the tree (gravity (0, 0, -params.gravity)).
        closures: The `Closure` list (row order of the constraint Jacobian).
        frames_a, frames_b: Frame ids of C_A and C_B per closure (``OP_FRAME``s).
        constraint_models: `RigidConstraintModel` (``CONTACT_3D``, LOCAL_WORLD_ALIGNED) per
            closure point: one at the joint centre, and for a ``revolute`` closure a second one
            `AXIS_POINT_OFFSET` along the axis (two points on the axis = a hinge).
        joint_ids: Joint name -> Pinocchio joint id.
        actuated: Velocity indices of the actuated joints, in input order, shape (3,).
        passive: The other velocity indices, shape (nv - 3,).
        ee_frame: Tripteron: frame id of the end-effector reference point r; 3-RPS: the
            platform body frame (centroid).
    """

    model: object
    closures: list
    frames_a: list
    frames_b: list
    constraint_models: list
    joint_ids: dict
    actuated: np.ndarray
    passive: np.ndarray
    ee_frame: int

    def q_of(self, coords, platform=None):
        """Configuration vector from joint coordinates (dict name -> value) [m, rad].

        Args:
            coords: One value per 1-dof joint.
            platform: 3-RPS: (position (3,), quaternion (4,) scalar first) of the platform.
        """
        q = pin.neutral(self.model)
        for name, value in coords.items():
            q[self.model.joints[self.joint_ids[name]].idx_q] = value
        if platform is not None:
            i = self.model.joints[self.joint_ids["platform_free"]].idx_q
            e = platform[1]
            q[i:i + 7] = [*platform[0], e[1], e[2], e[3], e[0]]  # Pinocchio: (x, y, z, w)
        return q


#: Distance of the second constraint point on a revolute closure's axis [m].
AXIS_POINT_OFFSET = 0.1


def pinocchio_system(params, variant="modified"):
    """Build the Pinocchio model of a mechanism from its generated URDF.

    Args:
        params: TripteronParams or RpsParams.
        variant: Tripteron ``"modified"`` / ``"original"``.

    Returns:
        PinocchioSystem.
    """
    model = pin.buildModelFromXML(urdf_string(params, variant))
    model.gravity = pin.Motion(np.array([0.0, 0.0, -params.gravity, 0.0, 0.0, 0.0]))
    cls = closures(params, variant)

    def add(name, body, pos, rot):
        body_frame = model.frames[model.getFrameId(body, pin.FrameType.BODY)]
        placement = body_frame.placement * pin.SE3(np.asarray(rot), np.asarray(pos))
        return model.addFrame(pin.Frame(name, body_frame.parentJoint, model.getFrameId(body),
                                        placement, pin.FrameType.OP_FRAME))

    frames_a = [add(f"{c.name}_a", c.body_a, c.pos_a, c.rot_a) for c in cls]
    frames_b = [add(f"{c.name}_b", c.body_b, c.pos_b, c.rot_b) for c in cls]
    constraint_models = []
    for c, fa, fb in zip(cls, frames_a, frames_b, strict=True):
        offsets = [0.0] + ([AXIS_POINT_OFFSET] if c.kind == "revolute" else [])
        for d in offsets:
            shift = pin.SE3(np.eye(3), np.array([0.0, 0.0, d]))
            pa, pb = model.frames[fa].placement * shift, model.frames[fb].placement * shift
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model,
                                          model.frames[fa].parentJoint, pa,
                                          model.frames[fb].parentJoint, pb,
                                          pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            cm.name = f"{c.name}_{d:g}"
            constraint_models.append(cm)
    joint_ids = {name: i for i, name in enumerate(model.names)}
    if params.mechanism == "tripteron":
        act_names = [f"rail_{limb.name}" for limb in params.limbs]
        ee = model.getFrameId("end_effector", pin.FrameType.BODY)
        ee_frame = model.addFrame(pin.Frame(
            "ee_reference", model.frames[ee].parentJoint, ee,
            model.frames[ee].placement * pin.SE3(np.eye(3), np.array(params.limbs[0].c)),
            pin.FrameType.OP_FRAME))
    else:
        act_names = [f"pu_{k}" for k in (1, 2, 3)]
        ee_frame = model.getFrameId("platform", pin.FrameType.BODY)
    actuated = np.array([model.joints[joint_ids[n]].idx_v for n in act_names])
    passive = np.setdiff1d(np.arange(model.nv), actuated)
    return PinocchioSystem(model, cls, frames_a, frames_b, constraint_models, joint_ids,
                           actuated, passive, ee_frame)
