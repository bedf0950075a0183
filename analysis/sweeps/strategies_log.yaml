# The strategy statistics with the GP on log stiffness (fixed hyperparameters:
# the paper's l = 3 mm, sigma_f = 1, alpha 0.01, on the standardized log),
# beside the GP on stiffness in strategies.yaml; the same scenarios, sets and
# seeds; lse, the default strategy.
#   palpate sweep analysis/sweeps/strategies_log.yaml --out results/sweeps/strategies_log
#   python -m analysis.sweep_report results/sweeps/strategies_log/results.csv
name: strategies_log
scenarios: [multimodal, multimodal_noisy, silicone_artery, liver_inclusion]
datasets: [whole_region_model_v2, pig_liver_20150826_region1]
strategies: [lse]
gp: [log]
seeds: 20
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
