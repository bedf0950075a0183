"""Where to probe next: the initial design, then a strategy on the GP posterior."""

import numpy as np

from systems.estimation.acquisition import ProbingStrategy, ProposalContext, make_strategy
from systems.estimation.gp import StiffnessGP


class ProbePlanner:
    """The Bayesian-optimization loop of Ayvali et al., Fig. 4.

    Proposes the initial design first (the ROI's boundary and interior
    points), then the strategy's choice among the ROI's candidate grid; each
    observed stiffness is added to the GP incrementally.

    Args:
        roi: ``RegionOfInterest`` in the tool frame.
        strategy: A ``ProbingStrategy`` or its name (one of
            ``acquisition.STRATEGIES``).
        gp: The ``StiffnessGP`` (default: the paper's, l = 3 mm).
        grid_n: Candidate grid points along each side of the ROI's box.
        n_interior: Interior points of the initial design (default: the
            paper's 15 for a rectangle, 12 for a polygon).
        seed: Seed of the strategy's random choices.
    """

    def __init__(self, roi, strategy="ei", gp=None, grid_n=100, n_interior=None, seed=0):
        self.roi = roi
        self.strategy = (
            strategy if isinstance(strategy, ProbingStrategy) else make_strategy(strategy)
        )
        self.gp = gp if gp is not None else StiffnessGP()
        self.candidates = roi.grid(n=grid_n)
        self.gp.set_prediction_grid(self.candidates)
        self.initial = roi.initial_design(n_interior=n_interior)
        self.rng = np.random.default_rng(seed)
        self.n_proposed = 0
        # Candidates the strategy may still choose (see ``mark_tried``).
        self.untried = np.ones(len(self.candidates), dtype=bool)

    def mark_tried(self, xy, radius):
        """Take the candidates within ``radius`` of (x, y) out of the strategy's choice.

        A robot does not probe one spot twice: where a probe aimed at a
        point touched beside it (a ball on a slope, an imperfect aim), the
        GP learns at the contact and the point itself keeps its variance,
        so EI would keep proposing it; where a probe failed (no contact),
        the GP learns nothing there at all. Both loops are broken by
        marking the point tried.
        """
        d = np.linalg.norm(self.candidates - np.asarray(xy, dtype=float)[:2], axis=1)
        self.untried &= d > radius

    @property
    def n_placed(self):
        """Probes placed by the strategy (after the initial design)."""
        return max(0, self.n_proposed - len(self.initial))

    def next_target(self, available=None, pose_gain=None):
        """The (x, y) of the next probe, m.

        Args:
            available: Optional (n_candidates,) boolean mask of the
                candidates the strategy may choose (e.g. where a replay still
                has unused data). The initial design and a fixed plan (the
                raster) ignore it.
            pose_gain: Optional function of (k, 2) positions giving the
                pose information a probe there would add
                (``ProposalContext.pose_gain``).
        """
        if self.n_proposed < len(self.initial):
            target = self.initial[self.n_proposed]
        elif self.gp.n_samples_ == 0:
            target = self.candidates[self.rng.integers(len(self.candidates))]
        else:
            # The strategies work in the GP's own values (the log of the
            # stiffness for a log GP); a threshold in N/m goes through
            # the context's to_latent.
            mean, std = self.gp.latent_grid(return_std=True)
            pool = np.arange(len(self.candidates))
            if not self.strategy.fixed_plan:
                mask = self.untried if available is None else self.untried & available
                if not mask.any():  # every candidate tried: let the strategy repeat
                    mask = np.ones(len(self.candidates), bool) if available is None else available
                pool = np.flatnonzero(mask)
                if pool.size == 0:
                    raise ValueError("no candidate is available")
            context = ProposalContext(
                observed_mean=self.gp.latent_observed(),
                grid_mean=mean,
                pose_gain=pose_gain,
                to_latent=self.gp.to_latent,
                from_latent=self.gp.from_latent,
            )
            i = self.strategy.propose(
                mean[pool],
                std[pool],
                self.candidates[pool],
                self.gp.latent_y_train_,
                self.n_placed,
                self.rng,
                context=context,
            )
            target = self.candidates[pool[i]]
        self.n_proposed += 1
        return np.array(target, dtype=float)

    def observe(self, xy, stiffness):
        """Add a probe's stiffness at its contact (x, y); NaN is skipped."""
        if np.isfinite(stiffness) and np.all(np.isfinite(xy)):
            self.gp.add(np.asarray(xy, dtype=float)[:2], float(stiffness))

    def stiffness_map(self):
        """Posterior mean and std on the candidate grid, N/m."""
        return self.gp.predict_grid(return_std=True)
