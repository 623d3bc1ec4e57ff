# 3-RPS parallel manipulator, Rahmani Hanzaki and Yoosefi. SI units; world frame = base frame, z up.
# Every entry: value, unit, source. The paper gives masses and inertias without units and no geometry (this project's assumptions below).
mechanism: rps
gravity: {value: 9.81, unit: m/s^2, source: "assumption of this project: the paper neglects gravity; trajectory files may set gravity = 0.0"}
singular_tol:
  value: 2.0e-2
  unit: "-"
  source: "measured (docs/singularity.md, python -m validate.singularity_scan): a pose is refused when sigma_min/sigma_max of the platform's closure Jacobian on (p, r_p dtheta) at locked legs is below this; above it the three models agree to <= 1.3e-12 relative and <= 3e-10 N, while they part by 2e-10 .. 6e-10 relative at 5e-3 .. 9e-4"
geometry:
  leg_angles: {value: [0.0, 120.0, 240.0], unit: deg, source: "assumption of this project: legs at alpha_k on base and platform"}
  base_radius: {value: 0.200, unit: m, source: "assumption of this project: A_k = r_b (cos alpha_k, sin alpha_k, 0)"}
  platform_radius: {value: 0.100, unit: m, source: "this project: fixed by the platform inertia read as an equilateral steel plate"}
  home_leg_length: {value: 0.300, unit: m, source: "this project: d_k = d0 at home, platform level at 0.282843 m"}
lower_leg:
  length: {value: 0.200, unit: m, source: "assumption of this project, links 2, 4, 6"}
  mass: {value: 0.123, unit: kg, source: "paper section 4, m_2 = m_4 = m_6"}
  com_distance: {value: 0.100, unit: m, source: "assumption of this project: CoM 0.100 m from A_k on the leg axis"}
  inertia:
    value: [1.53e-6, 1.63e-3, 1.63e-3]
    unit: kg m^2
    about: "A_k, axes (leg axis, normal, revolute axis)"
    source: "paper section 4, I_2 = diag(1.53, 1.63e3, 1.63e3) read as kg mm^2 about O_i (errata)"
upper_leg:
  length: {value: 0.160, unit: m, source: "assumption of this project: L_upper, top end at the ball"}
  mass: {value: 0.392, unit: kg, source: "paper section 4, m_3 = m_5 = m_7"}
  com_distance: {value: 0.080, unit: m, source: "assumption of this project: CoM 0.080 m below the ball on the leg axis"}
  inertia:
    value: [3.36e-3, 3.36e-3, 1.961e-5]
    unit: kg m^2
    about: "the rod's lower end, axes (revolute axis, normal, leg axis)"
    source: "paper section 4, I_3 = diag(3.36e3, 3.36e3, 19.61) read as kg mm^2 about O_i (errata)"
platform:
  mass: {value: 1.013, unit: kg, source: "paper section 4, m_8"}
  inertia:
    value: [1.28e-3, 1.141e-2, 1.267e-2]
    unit: kg m^2
    about: "ball 1 (B_1), axes (x toward the centroid, y, z the platform normal)"
    source: "paper section 4, I_8 = diag(1.28e3, 11.41e3, 12.67e3) read as kg mm^2 about O_8 = B_1 (errata)"
