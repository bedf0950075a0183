# Part of analysis/sweeps/strategies.yaml: Example 2 (the paper's noise),
# every strategy, seeds 15-19. Seeds 15-19 of the noise-free scenarios are
# the other file of this pair (strategies_sim_seeds15-19_random.yaml): there
# only the strategies with random choices run, since a strategy without them
# (lse, joint, ucb, maxvar, grid) on a noise-free scenario gives the same run
# at every seed (seeds 10-14: the same figures to the last digit; seeds 0-9,
# made before the prober's graded knots, differ from them in the fourth).
# Each part's results are kept in analysis/paper/strategies/parts/.
name: strategies_sim_seeds15-19_noisy
scenarios: [multimodal_noisy]
strategies: [ei, ei_plugin, lse, joint, ucb, maxvar, uniform, grid]
seeds: [15, 16, 17, 18, 19]
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
