# Part of analysis/sweeps/strategies.yaml: its simulated scenarios, seeds 0-9
# (the whole sweep's 960 runs do not fit in one session on this machine).
# The results of its parts, joined, resume the whole file: copy them into an
# empty folder and run palpate sweep analysis/sweeps/strategies.yaml --out it.
name: strategies_sim_seeds0-9
scenarios: [multimodal, multimodal_noisy, silicone_artery, liver_inclusion]
strategies: [ei, ei_plugin, lse, joint, ucb, maxvar, uniform, grid]
seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
