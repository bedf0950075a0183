# Part of analysis/sweeps/strategies.yaml: its simulated scenarios, seeds 5-9
# (the whole sweep's 960 runs do not fit in one session on this machine: 160
# simulated runs take about 65 min on 2 cores). Each part's results are kept in
# analysis/paper/strategies/parts/; joined, they resume the whole file: copy
# them into an empty folder and run palpate sweep analysis/sweeps/strategies.yaml
# --out it.
name: strategies_sim_seeds5-9
scenarios: [multimodal, multimodal_noisy, silicone_artery, liver_inclusion]
strategies: [ei, ei_plugin, lse, joint, ucb, maxvar, uniform, grid]
seeds: [5, 6, 7, 8, 9]
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
