# Where do limit cycles exist on a polar base at Moscow (latitude 55.8 deg)?
# A 2-D grid of the non-conservative drift torques (seed 000, eq. 4.2), theory only:
# first-order cycles (eq. 5.1) and the full model's closed orbits with their multipliers.
#   gyro_sweep examples/polar_m21_m22.yaml -o runs/polar_m21_m22
#   gyro_plot sweep runs/polar_m21_m22 -o docs/figures/sweep_polar_m21_m22.png
base: {scenario: moscow_stable}
mode: theory
axes:
  m21: {linspace: [-0.1, 0.1, 11]}
  m22: {linspace: [-0.1, 0.1, 11]}
