# Part of analysis/sweeps/strategies.yaml: its two recorded sets, seeds 0-19.
name: strategies_data
datasets: [whole_region_model_v2, pig_liver_20150826_region1]
strategies: [ei, ei_plugin, lse, joint, ucb, maxvar, uniform, grid]
seeds: 20
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
