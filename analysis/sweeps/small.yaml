# A small sweep (the tests' shape): 2 scenarios x 2 strategies x 2 seeds in
# the quasistatic fidelity, 19 + 21 probes, about a minute on 2 workers.
#   palpate sweep analysis/sweeps/small.yaml --out results/sweeps/small
#   python -m analysis.sweep_report results/sweeps/small/results.csv
name: small
scenarios: [multimodal, silicone_artery]
strategies: [ei, uniform]
seeds: 2
fidelity: quasistatic
probes: 40
checkpoints: [10, 20]
