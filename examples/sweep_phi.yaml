# The paper's Fig. angle_variation (experiment 3 of `cone-eval paper`): the capture
# percentage of the analytic pair against the cone half-angle Φ, for the paper's three
# parameter sets (cone_env.experiments.ANGLE_SETS), in full dynamics.
#
#   cone-eval sweep examples/sweep_phi.yaml --out results/sweep_phi.jsonl --plot results/sweep_phi.png
#
# 3 sets x 6 angles = 18 cells of 100 trials x 200 arrivals, seed 0: `cone-eval paper`
# runs each of them with the same seed, so the numbers are its Φ table's, bit for bit.
defender: analytic
attacker: analytic
seeds: [0]
trials: 100
arrivals: 200
params:
  phi_deg: [15, 30, 45, 60, 75, 90]
sets:  # each crossed with params; the other parameters keep the paper's values
  - {label: "r0=6, ρA=1, ρT=8, ν=0.85"}
  - {label: "ρA=0.9", rho_a: 0.9}
  - {label: "ν=0.8", nu: 0.8}
