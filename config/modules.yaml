# MuA-Ori module library.
#
# Every number is a mapping with its `source`:
#   paper    - stated in the text of Forte et al., "MuA-Ori: Multimodal Actuated Origami"
#   estimate - chosen by this project to respect every statement of the paper
#              (docs/model.md, section 2); replace with your own characterisation
#   measured   - a lab's own characterisation, entered by hand
#   calibrated - written by the estimator's self-calibration from logged sweeps
#
# Units are in the key names. Pressures are gauge, in kPa.
#
# A type's `cavity` may add `form: {value: piecewise_linear, knots_kpa: [...], source: estimate}`:
# the same curve interpolated linearly between the knots, which lets the simulator solve
# its dynamics in closed form. Without it the curve is the smooth tanh form.
schema: 1

geometry:
  edge_mm:   {value: 30.0, source: paper}
  height_mm: {value: 24.0, source: paper}
  alpha_deg: {value: 30.0, source: paper}

# Bending under vacuum in s1 stops when the caps touch.
theta_max_deg: {value: 21.7, spread: 0.3, source: paper}

# Key configurations (docs/model.md, section 2): A rest (s0, p=0), B extended (s0, p+),
# C just after the outward snap (s1, p+), D popped rest (s1, p=0), E contracted and bent
# (s1, p-), F just after the inward snap (s0, p-). u_z from the rest height h, theta the
# bending angle about the modified panel's hinge line, phi the twist added to alpha.
# The paper's text says these are nearly independent of Delta: the estimates below
# differ between Delta = 2, 3, 4 only slightly.
module_types:
  K:
    description: plain Kresling module, monostable (s0 only)
    # A K module has no thresholds; its keys B and F sit at the ends of its characterised
    # pressure range.
    characterised_range_kpa:
      min: {value: -21.2, source: estimate}
      max: {value: 26.1, source: estimate}
    structural_limits_kpa:
      min: {value: -60.0, source: estimate}
      max: {value: 60.0, source: estimate}
    keys:
      A: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 0.0, source: estimate}, phi_deg: {value: 0.0, source: estimate}}
      B: {u_z_mm: {value: 2.0, source: estimate}, theta_deg: {value: 0.0, source: estimate}, phi_deg: {value: -3.0, source: estimate}}
      F: {u_z_mm: {value: -5.0, source: estimate}, theta_deg: {value: 0.0, source: estimate}, phi_deg: {value: 6.0, source: estimate}}
    cavity:
      rest_volume_ml:        {value: 40.0, source: estimate}
      compliance_ml_per_kpa: {value: 0.5, source: estimate}
      stiffening_plus_kpa:   {value: 60.0, source: estimate}
      stiffening_minus_kpa:  {value: 40.0, source: estimate}

  "2":
    description: bistable module, modified panel depth 2 mm
    thresholds_kpa:
      plus:  {mean: 17.5, spread: 0.8, source: estimate}
      minus: {mean: -14.0, spread: 0.6, source: estimate}
    structural_limits_kpa:
      min: {value: -60.0, source: estimate}
      max: {value: 60.0, source: estimate}
    keys:
      A: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 0.0, source: estimate}, phi_deg: {value: 0.0, source: estimate}}
      B: {u_z_mm: {value: 1.8, source: estimate}, theta_deg: {value: 1.5, source: estimate}, phi_deg: {value: -2.8, source: estimate}}
      C: {u_z_mm: {value: 2.6, source: estimate}, theta_deg: {value: 3.2, source: estimate}, phi_deg: {value: -3.6, source: estimate}}
      D: {u_z_mm: {value: 1.2, source: estimate}, theta_deg: {value: 1.8, source: estimate}, phi_deg: {value: -1.8, source: estimate}}
      E: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 21.7, source: paper}, phi_deg: {value: 2.0, source: estimate}}
      F: {u_z_mm: {value: -4.8, source: estimate}, theta_deg: {value: 1.0, source: estimate}, phi_deg: {value: 5.8, source: estimate}}
    cavity:
      rest_volume_ml:        {value: 40.0, source: estimate}
      compliance_ml_per_kpa: {value: 0.5, source: estimate}
      stiffening_plus_kpa:   {value: 60.0, source: estimate}
      stiffening_minus_kpa:  {value: 40.0, source: estimate}
      pop_volume_ml:         {value: 1.0, source: estimate}

  "3":
    description: bistable module, modified panel depth 3 mm
    thresholds_kpa:
      plus:  {mean: 26.1, spread: 0.9, source: paper}
      minus: {mean: -21.2, spread: 0.7, source: paper}
    structural_limits_kpa:
      min: {value: -60.0, source: estimate}
      max: {value: 60.0, source: estimate}
    keys:
      A: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 0.0, source: estimate}, phi_deg: {value: 0.0, source: estimate}}
      B: {u_z_mm: {value: 2.0, source: estimate}, theta_deg: {value: 1.5, source: estimate}, phi_deg: {value: -3.0, source: estimate}}
      C: {u_z_mm: {value: 2.8, source: estimate}, theta_deg: {value: 3.2, source: estimate}, phi_deg: {value: -3.8, source: estimate}}
      D: {u_z_mm: {value: 1.3, source: estimate}, theta_deg: {value: 2.0, source: estimate}, phi_deg: {value: -2.0, source: estimate}}
      E: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 21.7, source: paper}, phi_deg: {value: 2.0, source: estimate}}
      F: {u_z_mm: {value: -5.0, source: estimate}, theta_deg: {value: 1.0, source: estimate}, phi_deg: {value: 6.0, source: estimate}}
    cavity:
      rest_volume_ml:        {value: 40.0, source: estimate}
      compliance_ml_per_kpa: {value: 0.5, source: estimate}
      stiffening_plus_kpa:   {value: 60.0, source: estimate}
      stiffening_minus_kpa:  {value: 40.0, source: estimate}
      pop_volume_ml:         {value: 1.6, source: estimate}

  "4":
    description: bistable module, modified panel depth 4 mm
    thresholds_kpa:
      plus:  {mean: 35.0, spread: 1.2, source: estimate}
      minus: {mean: -28.5, spread: 1.0, source: estimate}
    # Delta >= 4 mm needs so much pressure that Delta = 5 mm breaks before snapping (paper):
    # the 4 mm module's structural limit sits close above its threshold.
    structural_limits_kpa:
      min: {value: -60.0, source: estimate}
      max: {value: 50.0, source: estimate}
    keys:
      A: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 0.0, source: estimate}, phi_deg: {value: 0.0, source: estimate}}
      B: {u_z_mm: {value: 2.2, source: estimate}, theta_deg: {value: 1.5, source: estimate}, phi_deg: {value: -3.2, source: estimate}}
      C: {u_z_mm: {value: 3.0, source: estimate}, theta_deg: {value: 3.2, source: estimate}, phi_deg: {value: -4.0, source: estimate}}
      D: {u_z_mm: {value: 1.4, source: estimate}, theta_deg: {value: 2.2, source: estimate}, phi_deg: {value: -2.2, source: estimate}}
      E: {u_z_mm: {value: 0.0, source: estimate}, theta_deg: {value: 21.7, source: paper}, phi_deg: {value: 2.0, source: estimate}}
      F: {u_z_mm: {value: -5.2, source: estimate}, theta_deg: {value: 1.0, source: estimate}, phi_deg: {value: 6.2, source: estimate}}
    cavity:
      rest_volume_ml:        {value: 40.0, source: estimate}
      compliance_ml_per_kpa: {value: 0.5, source: estimate}
      stiffening_plus_kpa:   {value: 60.0, source: estimate}
      stiffening_minus_kpa:  {value: 40.0, source: estimate}
      pop_volume_ml:         {value: 2.2, source: estimate}
