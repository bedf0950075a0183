# The strategy statistics (issues 7 and 16): each strategy on the four
# simulated scenarios (quasistatic fidelity) and replayed on the two recorded
# probing sets, 20 seeds each, 19 + 100 probes.
#   palpate sweep analysis/sweeps/strategies.yaml --out results/sweeps/strategies
#   python -m analysis.sweep_report results/sweeps/strategies/results.csv
# The paper's EI (ei), EI on the best posterior mean (ei_plugin), level-set
# estimation of the stiff region (lse), lse sharing every fourth probe with
# the registration (joint; on recorded data, with no CAD model, it is lse),
# UCB, maximum variance, uniform sampling and the raster (grid). The same
# with maximum-likelihood GP hyperparameters: strategies_ml.yaml.
name: strategies
scenarios: [multimodal, multimodal_noisy, silicone_artery, liver_inclusion]
datasets: [whole_region_model_v2, pig_liver_20150826_region1]
strategies: [ei, ei_plugin, lse, joint, ucb, maxvar, uniform, grid]
seeds: 20
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
