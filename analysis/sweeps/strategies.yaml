# The strategy statistics of the paper reproduction (issue 7): each strategy
# on the four simulated scenarios (quasistatic fidelity) and replayed on the
# two recorded probing sets, 20 seeds each, 19 + 100 probes.
#   palpate sweep analysis/sweeps/strategies.yaml --out results/sweeps/strategies
#   python -m analysis.sweep_report results/sweeps/strategies/results.csv
name: strategies
scenarios: [multimodal, multimodal_noisy, silicone_artery, liver_inclusion]
datasets: [whole_region_model_v2, pig_liver_20150826_region1]
strategies: [ei, ucb, maxvar, uniform, grid]
seeds: 20
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
