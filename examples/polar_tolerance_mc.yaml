# A batch of instruments whose drift torques are known to a tolerance (polar base, Moscow):
# m21, m22 = 0.1 +- 0.01 (normal, one sigma). What spread of cone angles rho* do they settle to?
#   gyro_sweep examples/polar_tolerance_mc.yaml -o runs/polar_tolerance_mc
#   gyro_plot sweep runs/polar_tolerance_mc
base: {scenario: moscow_stable}
mode: theory
axes:
  m21: {normal: [0.1, 0.01]}
  m22: {normal: [0.1, 0.01]}
monte_carlo: {count: 16, seed: 1}
