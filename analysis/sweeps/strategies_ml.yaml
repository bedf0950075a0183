# The strategy statistics with the GP's hyperparameters by maximum likelihood
# (refitted every 10 stiffness observations from the 10th), beside the
# paper's fixed ones in strategies.yaml; the same scenarios, sets and seeds.
#   palpate sweep analysis/sweeps/strategies_ml.yaml --out results/sweeps/strategies_ml
name: strategies_ml
scenarios: [multimodal, multimodal_noisy, silicone_artery, liver_inclusion]
datasets: [whole_region_model_v2, pig_liver_20150826_region1]
strategies: [ei_plugin, lse]
gp: [ml]
seeds: 20
fidelity: quasistatic
probes: 119
checkpoints: [20, 40, 60, 100]
iou_target: 0.8
