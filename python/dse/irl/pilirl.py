"""PILIRL: path-integral latent maximum-entropy IRL by expectation maximisation (Section IV).

N reward functions ``theta_c`` and priors ``psi(c)``. Each training epoch is one EM iteration:

* E-step (Eq. 3): ``beta_c(pi^D) = p(pi^D | theta_c) psi(c) / sum_c' p(pi^D | theta_c') psi(c')``
  for every training demonstration, under the current parameters;
* M-step: ``psi(c) = mean beta_c`` (Eq. 4), then one pass of mini-batch Adam on
  ``-sum_D sum_c beta_c log p(pi^D | theta_c)`` (Eq. 5), whose gradient in ``theta_c`` is
  ``beta_c (f_D - E_p[f])`` (Eq. 6): a generalised EM step (the M-step improves, not maximises).

Online (no demonstration while driving) the mixture beta of a cycle comes from one of two rules
(``online_rule``), and the planner gets the single linear reward ``theta = sum_c beta_c theta_c``
(its optimal policy and the reported weights use it), while ED and -log p(pi^D) are taken under
the latent model's own policy distribution ``sum_c beta_c p(pi | theta_c)``:

* ``"situation"`` (default): ``beta = psi_s``, the mean training posterior (E-step) of the
  training cycles with the cycle's online situation label s (dse._core.SituationRule: known at
  the cycle's time), shrunk towards ``psi`` by ``SITUATION_PRIOR_CYCLES`` pseudo-cycles;
* ``"paper"``: the paper's rule, ``beta_c ∝ psi(c) p(pi*_{k-1} | theta_c)`` from the optimal
  policy of the previous cycle under the reward used there (the priors at a drive start or a
  gap). The evidence is the planner's own choice, so the rule can only confirm the mixture it
  started from; :meth:`score` reports its figures beside the chosen rule's (``*_paper``).

EM from a random start is local: with the clusters drawn apart at random (the paper's start,
``split_epoch`` 0), the mixture on the real buffer ended worse than one global reward (validation
d(zeta, pi*) 1.14 m against PIIRL's 1.07 m). The default grows the mixture from the global
reward instead, as mixtures are grown by splitting (Linde, Buzo and Gray's vector quantiser,
HTK's mixing-up): the N clusters start as one, at PIIRL's start, and stay one for ``split_epoch``
epochs (identical clusters get identical responsibilities, so the tied model *is* PIIRL: same
weights, same steps); then every cluster is moved by Gaussian noise of ``split_std`` in log theta
and Adam's moments restart, and EM separates them. The epochs before the split are candidates of
the validation selection like any other, so on validation the mixture can only match or beat
the global reward it grew from.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from dse.irl.base import EVAL_CHUNK, LOG_THETA_CLAMP, RewardModel
from dse.irl.data import CycleData
from dse.irl.maths import NUM_FEATURES, FeatureScale

#: The PILIRL online rules (module docstring).
ONLINE_RULES = ("situation", "paper")
#: Situation ids 1..N_SITUATIONS get their own prior row (others use psi).
N_SITUATIONS = 4
#: Pseudo-cycles of ``psi`` mixed into each situation's mean posterior (a rare label stays near
#: the global priors).
SITUATION_PRIOR_CYCLES = 10.0
#: The split's defaults (module docstring): chosen on the real buffer's validation files among
#: splits after 2 and 4 epochs with noise 0.3 and 1.0 (0.3 after 2: 1.04 m, the others 1.05-1.08).
SPLIT_EPOCH = 2
SPLIT_STD = 0.3


class PILIRL(RewardModel):
    """``log_theta`` (N, 15) parameters; ``psi`` (N,) a buffer (the M-step sets it in closed
    form). With ``split_epoch`` k >= 1 the N clusters start as one, at Gaussian noise of
    ``init_std`` around 0 (PIIRL's start for the same seed and spread), and are split by noise of
    ``split_std`` before epoch k + 1 (module docstring); with k = 0 each starts at noise of its
    own (the paper's random start). ``epochs_begun`` counts the E-steps (saved with the model,
    so a resumed run splits at the same epoch)."""

    method: ClassVar[str] = "pilirl"
    score_extras: ClassVar[tuple[str, ...]] = (
        "ed_posterior",
        "nll_posterior",
        "ed_paper",
        "optimal_distance_paper",
    )
    psi: torch.Tensor
    psi_by_situation: torch.Tensor
    epochs_begun: torch.Tensor

    def __init__(
        self,
        feature_scale: FeatureScale,
        clusters: int = 4,
        init_std: float = 0.5,
        seed: int = 0,
        online_rule: str = "situation",
        split_epoch: int = SPLIT_EPOCH,
        split_std: float = SPLIT_STD,
    ):
        super().__init__(feature_scale)
        if clusters < 1:
            raise ValueError(f"PILIRL: clusters must be >= 1, got {clusters}")
        if isinstance(split_epoch, bool) or not isinstance(split_epoch, int) or split_epoch < 0:
            raise ValueError(f"PILIRL: split_epoch must be an integer >= 0, got {split_epoch!r}")
        if not (isinstance(split_std, (int, float)) and math.isfinite(split_std)):
            raise ValueError(f"PILIRL: split_std must be a finite number, got {split_std!r}")
        if split_std <= 0 and split_epoch > 0 and clusters > 1:
            raise ValueError(
                f"PILIRL: split_std must be > 0 to split the clusters, got {split_std!r}"
            )
        if online_rule not in ONLINE_RULES:
            raise ValueError(
                f"PILIRL: online_rule must be one of {list(ONLINE_RULES)}, got {online_rule!r}"
            )
        self.online_rule = online_rule
        self.split_epoch, self.split_std, self._seed = split_epoch, float(split_std), seed
        gen = torch.Generator().manual_seed(seed)
        rows = 1 if split_epoch > 0 else clusters
        init = init_std * torch.randn((rows, NUM_FEATURES), generator=gen)
        self.log_theta = nn.Parameter(init.expand(clusters, -1).clone())
        self.register_buffer("epochs_begun", torch.zeros((), dtype=torch.int64))
        self._fresh_optimizer = False
        self.register_buffer("psi", torch.full((clusters,), 1.0 / clusters))
        self.register_buffer("psi_by_situation", torch.full((N_SITUATIONS, clusters), 1 / clusters))
        self._beta: torch.Tensor | None = None
        self._betas: list[torch.Tensor] = []  # the epoch's E-step, per window

    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        """As torch's; a model saved before ``psi_by_situation`` existed gets ``psi`` in every
        row (its online rule is then "paper", the only one it had: see TrainConfig), and one
        saved before ``epochs_begun`` existed never splits (it started apart: split_epoch 0)."""
        state_dict = dict(state_dict)
        if "psi" in state_dict and "psi_by_situation" not in state_dict:
            state_dict["psi_by_situation"] = state_dict["psi"].expand(N_SITUATIONS, -1).clone()
        if "log_theta" in state_dict and "epochs_begun" not in state_dict:
            state_dict["epochs_begun"] = torch.tensor(self.split_epoch + 1, dtype=torch.int64)
        return super().load_state_dict(state_dict, strict=strict, assign=assign)

    @property
    def clusters(self) -> int:
        return int(self.log_theta.shape[0])

    def cluster_logits(self, features: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Logits ``-theta_c . f`` (B, N, P) of every cluster, ``-inf`` at invalid policies."""
        theta = self.theta_raw(self.log_theta)  # (N, 15)
        logits = -torch.einsum("bpf,nf->bnp", features, theta)
        return logits.masked_fill(~valid.unsqueeze(1), float("-inf"))

    def demo_log_likelihoods(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        """``log p(pi^D | theta_c)`` (B, N) of the cycles ``idx``."""
        lp = torch.log_softmax(self.cluster_logits(data.features[idx], data.valid[idx]), dim=-1)
        demo = data.demo_index[idx].view(-1, 1, 1).expand(-1, self.clusters, 1)
        return lp.gather(2, demo).squeeze(2)

    @torch.no_grad()
    def e_step(self, data: CycleData) -> tuple[torch.Tensor, float]:
        """Responsibilities beta (n, N) of every target cycle (zero rows elsewhere) and the mean
        mixture log-likelihood ``mean_D log sum_c psi(c) p(pi^D | theta_c)`` (nats)."""
        beta, total = self._e_step_sum(data)
        return beta, total / max(len(data.target_indices), 1)

    @torch.no_grad()
    def _e_step_sum(self, data: CycleData) -> tuple[torch.Tensor, float]:
        """:meth:`e_step` with the log-likelihood summed over the target cycles."""
        beta = torch.zeros((len(data), self.clusters))
        targets = data.target_indices
        total = 0.0
        log_psi = self.psi.clamp(min=1e-12).log()
        for lo in range(0, len(targets), EVAL_CHUNK):
            idx = targets[lo : lo + EVAL_CHUNK]
            joint = self.demo_log_likelihoods(data, idx) + log_psi
            total += float(torch.logsumexp(joint, dim=1).sum())
            beta[idx] = torch.softmax(joint, dim=1)
        return beta, total

    def mixture_log_likelihood(self, data: CycleData) -> float:
        """The EM objective (mean over target cycles, nats); rises over EM iterations."""
        return self.e_step(data)[1]

    def fresh_optimizer(self) -> bool:
        """True once after the epoch whose :meth:`begin_epoch` split the clusters."""
        fresh, self._fresh_optimizer = self._fresh_optimizer, False
        return fresh

    @torch.no_grad()
    def _split(self) -> None:
        """Moves every cluster by noise of ``split_std`` (the same draw in every process of a
        data-parallel group: a generator of the model's seed)."""
        gen = torch.Generator().manual_seed(self._seed + 1)
        noise = torch.randn(self.log_theta.shape, generator=gen)
        self.log_theta.add_(self.split_std * noise)
        self._fresh_optimizer = True

    def begin_epoch(self, windows: Iterable[CycleData]) -> dict[str, float]:
        """The split where its epoch has come (class docstring), then the E-step over every
        window (the responsibilities of all target cycles, kept per window for
        :meth:`batch_loss`), then psi and the per-situation priors from them."""
        if (
            self.clusters > 1
            and self.split_epoch > 0
            and int(self.epochs_begun) == self.split_epoch
        ):
            self._split()
        self.epochs_begun += 1
        betas, target_beta, target_situation = [], [], []
        total, count = 0.0, 0
        for data in windows:
            beta, ll_sum = self._e_step_sum(data)
            targets = data.target_indices
            betas.append(beta)
            target_beta.append(beta[targets])
            target_situation.append(data.situation[targets])
            total, count = total + ll_sum, count + len(targets)
            del data  # before the next is read: one window alive (CycleStream.read)
        self._betas = betas
        self._beta = betas[0] if len(betas) == 1 else None
        ll = total / max(count, 1)
        beta_t, situation = torch.cat(target_beta), torch.cat(target_situation)
        self.psi.copy_(beta_t.mean(0))
        for s in range(1, N_SITUATIONS + 1):
            b = beta_t[situation == s]
            prior = SITUATION_PRIOR_CYCLES * self.psi
            self.psi_by_situation[s - 1] = (b.sum(0) + prior) / (len(b) + SITUATION_PRIOR_CYCLES)
        return {"mixture_ll": ll, **{f"psi_{c}": float(p) for c, p in enumerate(self.psi)}}

    def begin_window(self, k: int, data: CycleData) -> None:
        self._beta = self._betas[k]

    def situation_prior(self, situation: torch.Tensor) -> torch.Tensor:
        """``psi_s`` (n, N) of the online labels ``situation`` (n,) (``psi`` outside 1..4)."""
        g = situation.long() - 1
        inside = (g >= 0) & (g < N_SITUATIONS)
        rows = self.psi_by_situation[g.clamp(0, N_SITUATIONS - 1)]
        return torch.where(inside.unsqueeze(1), rows, self.psi.expand(len(g), -1))

    def batch_loss(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        if self._beta is None or self._beta.shape[0] != len(data):
            raise RuntimeError("PILIRL.batch_loss(): begin_epoch() (the E-step) must run first")
        ll = self.demo_log_likelihoods(data, idx)
        return -(self._beta[idx] * ll).sum(1).mean()

    def batch_log_theta(self, data: CycleData, idx: torch.Tensor) -> torch.Tensor:
        """Training-time weights: the mixture under the prior (used only where no sequence is
        available; evaluation uses :meth:`infer_log_theta`)."""
        theta = (self.psi.unsqueeze(1) * self.log_theta.exp()).sum(0)
        return theta.log().expand(len(idx), -1)

    @torch.no_grad()
    def online_pass(
        self, data: CycleData, scores: bool = True, rule: str | None = None
    ) -> dict[str, torch.Tensor]:
        """The online cluster mixture of every cycle, in drive order (module docstring), under
        ``rule`` (default: the model's ``online_rule``): beta (n, N) ("situation": the prior of
        the cycle's label; "paper": from the optimal policy of the previous cycle under the
        reward used there), and ``optimal`` (n,) the planner's choice under the mixed reward
        (index 0 where no policy is valid).

        The recursion is sequential (cycle k's mixture picks the policy that is cycle k+1's
        evidence), so the batched torch work is done per chunk (each cluster's values and
        log-probabilities of every policy) and only the small per-cycle step runs in numpy:
        the mixed reward's value ``-f . sum_c beta_c theta_c`` is ``sum_c beta_c value_c``.

        ``scores``: also, from the same per-chunk cluster log-probabilities (one pass over the
        data for the whole evaluation), per-cycle ``ed`` / ``nll`` under ``sum_c beta_c p(pi |
        theta_c)`` with the online beta, and ``ed_posterior`` / ``nll_posterior`` with the
        training-time posterior beta of the demonstration itself (E-step, Eq. 3)."""
        n, clusters = len(data), self.clusters
        rule = rule or self.online_rule
        by_label = (
            self.situation_prior(data.situation).numpy().astype(np.float64)
            if rule == "situation"
            else None
        )
        log_psi_t = self.psi.clamp(min=1e-12).log()
        log_psi = log_psi_t.numpy().astype(np.float64)
        psi = self.psi.numpy().astype(np.float64)
        betas = np.empty((n, clusters))
        optimal = np.zeros(n, dtype=np.int64)
        names = ("ed", "nll", "ed_posterior", "nll_posterior") if scores else ()
        out = {k: torch.empty(n) for k in names}
        prev = data.prev.numpy()
        evidence: np.ndarray | None = None  # log p(pi*_{k-1} | theta_c) (N,)
        for lo in range(0, n, EVAL_CHUNK):
            hi = min(lo + EVAL_CHUNK, n)
            valid = data.valid[lo:hi]
            logits = self.cluster_logits(data.features[lo:hi], valid)  # (c, N, P)
            lp_t = torch.log_softmax(logits, dim=2)
            lp = lp_t.numpy()
            # Values -theta_c . f, invalid policies far below any valid one (finite, so that
            # the mixture of the clusters' values needs no mask per cycle).
            value = logits.masked_fill(~valid.unsqueeze(1), -1e30).numpy()
            ok = valid.any(1).numpy()
            if by_label is not None:
                # No recursion: the chunk's mixtures and choices at once (index 0 where no
                # policy is valid, as below).
                betas[lo:hi] = by_label[lo:hi]
                mixed = np.einsum("cn,cnp->cp", by_label[lo:hi].astype(np.float32), value)
                optimal[lo:hi] = np.where(ok, mixed.argmax(1), 0)
            else:  # the paper's rule: cycle k's choice is cycle k+1's evidence
                for i in range(hi - lo):
                    k = lo + i
                    if prev[k] < 0 or evidence is None:
                        beta = psi
                    else:
                        z = log_psi + evidence
                        e = np.exp(z - z.max())
                        beta = e / e.sum()
                    betas[k] = beta
                    if not ok[i]:
                        evidence = None
                        continue
                    # The planner's choice under the mixed reward sum_c beta_c theta_c.
                    optimal[k] = int(np.argmax(beta.astype(np.float32) @ value[i]))
                    evidence = lp[i, :, optimal[k]].astype(np.float64)
            if not scores:
                continue
            # ED of each cluster's own distribution (c, N), and log p(pi^D | theta_c) (c, N):
            # a mixture's ED and NLL are then small (c, N) reductions.
            cluster_ed = (lp_t.exp().nan_to_num(0.0) * data.distance[lo:hi].unsqueeze(1)).sum(2)
            demo = data.demo_index[lo:hi].view(-1, 1, 1).expand(-1, clusters, 1)
            demo_lp = lp_t.gather(2, demo).squeeze(2)
            online = torch.from_numpy(betas[lo:hi].astype(np.float32))
            posterior = torch.softmax(demo_lp + log_psi_t, dim=1)
            for suffix, beta_t in (("", online), ("_posterior", posterior)):
                out[f"ed{suffix}"][lo:hi] = (beta_t * cluster_ed).sum(1)
                mix = torch.logsumexp(demo_lp + beta_t.clamp(min=1e-12).log(), dim=1)
                out[f"nll{suffix}"][lo:hi] = -mix
        out["beta"] = torch.from_numpy(betas.astype(np.float32))
        out["optimal"] = torch.from_numpy(optimal)
        return out

    def online_beta(self, data: CycleData) -> torch.Tensor:
        """Online cluster mixture beta (n, N) of every cycle (:meth:`online_pass`)."""
        return self.online_pass(data, scores=False)["beta"]

    def mixed_log_theta(self, beta: torch.Tensor) -> torch.Tensor:
        """The planner's linear reward ``log sum_c beta_c theta_c`` (n, 15), normalised."""
        theta_c = self.log_theta.clamp(-LOG_THETA_CLAMP, LOG_THETA_CLAMP).exp()
        return (beta @ theta_c).log()

    @torch.no_grad()
    def infer_log_theta(self, data: CycleData, history: int | None = None) -> torch.Tensor:
        """The linear reward the planner gets (:meth:`mixed_log_theta`) with the online beta."""
        return self.mixed_log_theta(self.online_beta(data))

    @torch.no_grad()
    def score(self, data: CycleData, history: int | None = None) -> dict[str, torch.Tensor]:
        """As the base class, but ED and NLL under the latent model's own policy distribution
        ``p(pi) = sum_c beta_c p(pi | theta_c)`` with the online beta; the optimal policy and the
        weights are those of the planner's mixed linear reward. Adds ``ed_posterior`` and
        ``nll_posterior`` (:attr:`score_extras`): the same under the training-time posterior
        mixture (beta from the demonstration itself), what the clustering achieves when the
        cluster is known, against which the online rule is measured; and ``ed_paper`` /
        ``optimal_distance_paper``: ED and d(zeta, pi*) under the paper's online rule."""
        s = self.online_pass(data)
        opt = s["optimal"]
        paper = s if self.online_rule == "paper" else self.online_pass(data, rule="paper")
        dist = data.distance
        return {
            **{k: s[k] for k in ("ed", "nll", "ed_posterior", "nll_posterior")},
            "ed_paper": paper["ed"],
            "optimal_distance_paper": dist.gather(1, paper["optimal"].view(-1, 1)).squeeze(1),
            "optimal": opt,
            "optimal_distance": data.distance.gather(1, opt.view(-1, 1)).squeeze(1),
            "theta_raw": self.theta_raw(self.mixed_log_theta(s["beta"])),
        }

    @torch.no_grad()
    def posterior(self, data: CycleData) -> torch.Tensor:
        """Training-time responsibilities beta (n, N) from the demonstrations (E-step)."""
        return self.e_step(data)[0]
