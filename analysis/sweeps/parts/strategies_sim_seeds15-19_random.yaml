# Part of analysis/sweeps/strategies.yaml: the noise-free scenarios, seeds
# 15-19, the strategies whose choices the seed changes (EI's and EI plug-in's
# random pure-exploration probe every fifth, uniform sampling). The others
# (lse, joint, ucb, maxvar, grid) give the same run at every seed on a
# noise-free scenario (seeds 10-14: the same figures to the last digit; seeds
# 0-9, made before the prober's graded knots, differ from them in the
# fourth), so their seeds 15-19 are not run again; Example 2's are in
# strategies_sim_seeds15-19_noisy.yaml. Each part's results are kept in
# analysis/paper/strategies/parts/.
name: strategies_sim_seeds15-19_random
scenarios: [multimodal, silicone_artery, liver_inclusion]
strategies: [ei, ei_plugin, uniform]
seeds: [15, 16, 17, 18, 19]
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
