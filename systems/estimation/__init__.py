"""The estimation core: stiffness fit, GP, acquisition, CMU registration, metrics.

Nothing here imports pydrake: it runs on recorded data and tests in
milliseconds; the estimator LeafSystem only hosts it.
"""
