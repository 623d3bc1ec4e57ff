# Tripteron (3-PRRR), Arian, Danaei, Tale-Masouleh (2018). SI units; world frame z up.
# Every entry: value, unit, source. The analytical model, the URDF and the MJCF all derive from this file.
mechanism: tripteron
gravity: {value: 9.81, unit: m/s^2, source: "paper section 5: gravity vector -9.81 k m/s^2"}
singular_tol:
  value: 2.0e-2
  unit: "-"
  source: "measured (docs/singularity.md, python -m validate.singularity_scan): a pose is refused when a limb's sigma_min/sigma_max of its passive Jacobian block (tip-speed units), tan(phi'/2) with phi' the elbow angle from stretched or folded, is below this (phi' < 2.3 deg); above it the three models agree to <= 6e-13 relative and <= 4e-10 N, while they part by ~1e-9 relative at 4.9e-4 and by 3.3e2 N (5.6e-5) at 1.55e-6, 1e-12 m short of a stretched limb"
limbs:
  x:
    axis: {value: [1.0, 0.0, 0.0], unit: "-", source: "paper section 2: rails along i, j, k"}
    b: {value: [0.0, 0.04, 0.063], unit: m, source: "paper Table 1 (printed for all limbs; valid for the x limb only, errata T1)"}
    c: {value: [0.0, 0.05, 0.0], unit: m, source: "assumption of this project: the paper omits c_i"}
    elbow_sign: {value: 1, unit: "-", source: "branch of printed eq. (9): upper link turned by +acos about +i"}
  y:
    axis: {value: [0.0, 1.0, 0.0], unit: "-", source: "paper section 2"}
    b: {value: [1.10, 0.0, 0.063], unit: m, source: "assumption of this project: Table 1's b cannot reach eq. (71)"}
    c: {value: [-0.05, 0.0, 0.0], unit: m, source: "assumption of this project: the paper omits c_i"}
    elbow_sign: {value: 1, unit: "-", source: "branch of printed eq. (16): +acos about +j"}
  z:
    axis: {value: [0.0, 0.0, 1.0], unit: "-", source: "paper section 2"}
    b: {value: [1.00, 0.80, 0.0], unit: m, source: "assumption of this project: Table 1's b cannot reach eq. (71)"}
    c: {value: [-0.05, -0.05, 0.0], unit: m, source: "assumption of this project: the paper omits c_i"}
    elbow_sign: {value: -1, unit: "-", source: "eqs. (15), (17) measure alpha_z clockwise about +k: -acos about +k"}
upper_link:
  length: {value: 0.443, unit: m, source: "paper Table 1, u_i"}
  mass: {value: 2.0, unit: kg, source: "paper Table 1, m_ui"}
  com_ratio: {value: 0.5, unit: "-", source: "paper Table 1, gamma_ui (CoM at gamma*u from the slider revolute)"}
  inertia_com:
    value: [1.0e-4, 0.0327, 0.0327]
    unit: kg m^2
    source: "paper Table 1, I_ui = 0.0327 about the CoM and the rail axis; the normal axis equal; own axis 1e-4 (assumption, docs/architecture.md section 3). Order: (link axis, rail axis, link axis x rail axis)"
lower_link:
  length: {value: 0.392, unit: m, source: "paper Table 1, l_i"}
  mass: {value: 1.75, unit: kg, source: "paper Table 1, m_li"}
  com_ratio: {value: 0.5, unit: "-", source: "paper Table 1, gamma_li (CoM at gamma*l from the elbow)"}
  inertia_com:
    value: [1.0e-4, 0.0224, 0.0224]
    unit: kg m^2
    source: "paper Table 1, I_li = 0.0224 about the CoM and the rail axis; the normal axis equal; own axis 1e-4 (assumption). Order: (link axis, rail axis, link axis x rail axis)"
slider:
  mass: {value: 0.5, unit: kg, source: "assumption of this project: the paper omits the slider mass m_p"}
  inertia: {value: [1.0e-3, 1.0e-3, 1.0e-3], unit: kg m^2, source: "assumption of this project: diagonal in world axes, CoM at R1"}
end_effector:
  mass: {value: 0.75, unit: kg, source: "paper section 5, m_EE"}
  inertia: {value: [1.0e-3, 1.0e-3, 1.0e-3], unit: kg m^2, source: "assumption of this project: diagonal in world axes, CoM at r; it never rotates"}
