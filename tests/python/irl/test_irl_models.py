"""PIIRL, PILIRL and PIDIRL on synthetic policy sets with known rewards."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

import dse
from dse.irl import PIDIRL, PIIRL, PILIRL, FeatureScale, PIDIRLSet, PIIRLSituation
from dse.irl.data import subset_indices
from dse.irl.synthetic import synthetic_cycles
from dse.irl.train import fit

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b))


def _true_theta(rng: np.random.Generator, spread: float = 0.5) -> np.ndarray:
    """A theta* for raw synthetic features: O(1) weights in normalised units."""
    return np.exp(rng.normal(0.0, spread, 15))


SCALES = 10.0 ** np.linspace(-1.5, 1.5, 15)  # raw feature magnitudes, 3 decades


def _data(seed: int, thetas_norm: list[np.ndarray], **kw):
    """Synthetic cycles whose demonstrations follow thetas given in units of SCALES."""
    thetas = [t / SCALES for t in thetas_norm]
    data, style = synthetic_cycles(np.random.default_rng(seed), thetas, feature_scales=SCALES, **kw)
    return data, style, thetas


def test_piirl_recovers_a_known_theta_from_boltzmann_demonstrations() -> None:
    theta_star = _true_theta(np.random.default_rng(1))
    data, _, (truth,) = _data(0, [theta_star], cycles=500, policies=128)
    model = PIIRL(FeatureScale.from_features(data.features, data.valid), init_std=0.5, seed=0)
    losses = fit(model, data, epochs=20, lr=0.05, batch_size=32)
    learned = model.theta_raw(model.log_theta[0]).detach().numpy()
    assert losses[-1] < losses[0]
    assert _cos(learned, truth) > 0.95, (learned / truth).round(2)


def test_situation_piirl_fits_labelled_styles_better_than_one_theta() -> None:
    rng = np.random.default_rng(2)
    data, _, (ta, tb) = _data(1, [_true_theta(rng, 1.0), _true_theta(rng, 1.0)], cycles=400)
    scale = FeatureScale.from_features(data.features, data.valid)
    one, per = PIIRL(scale, seed=0), PIIRLSituation(scale, seed=0)
    l_one = fit(one, data, epochs=15, lr=0.05)[-1]
    l_per = fit(per, data, epochs=15, lr=0.05)[-1]
    assert l_per < l_one - 0.05
    learned = per.theta_raw(per.log_theta).detach().numpy()
    assert _cos(learned[0], ta) > 0.9 and _cos(learned[1], tb) > 0.9


def test_em_raises_the_likelihood_on_a_two_style_mixture() -> None:
    rng = np.random.default_rng(3)
    styles = [_true_theta(rng, 1.0), _true_theta(rng, 1.0)]
    data, style, _ = _data(2, styles, cycles=400)
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PILIRL(scale, clusters=2, init_std=1.0, seed=0)
    optimizer = torch.optim.Adam(model.parameters(), lr=0.05)
    from dse.irl.train import run_epoch

    ll = [run_epoch(model, optimizer, data, 32, seed=e)[0]["mixture_ll"] for e in range(15)]
    final = model.mixture_log_likelihood(data)
    assert final > ll[0] + 0.5
    # Generalised EM: the likelihood rises every iteration (up to mini-batch noise).
    assert all(b > a - 1e-2 for a, b in itertools.pairwise(ll)), np.round(ll, 3)
    # The mixture beats one linear reward, and the responsibilities find the two styles.
    single = PIIRL(scale, seed=0)
    single_ll = -fit(single, data, epochs=15, lr=0.05)[-1]
    assert final > single_ll
    found = model.posterior(data).argmax(1).numpy()
    acc = max(np.mean(found == style), np.mean(found != style))
    assert acc > 0.75
    np.testing.assert_allclose(float(model.psi.sum()), 1.0, rtol=1e-5)


def test_pilirl_grows_from_piirl_and_splits_at_its_epoch() -> None:
    """The default start: the clusters are PIIRL (same start, same steps) for split_epoch
    epochs, then move apart by the split's noise with Adam's moments restarted; a resumed model
    splits at the same epoch; a model saved before the split existed never splits."""
    from dse.irl.train import make_optimizer, run_epoch

    rng = np.random.default_rng(3)
    data, _, _ = _data(2, [_true_theta(rng, 1.0), _true_theta(rng, 1.0)], cycles=300)
    scale = FeatureScale.from_features(data.features, data.valid)
    model, single = PILIRL(scale, clusters=3, init_std=0.5, seed=4), PIIRL(scale, seed=4)
    opt, opt1 = make_optimizer(model, 0.05), make_optimizer(single, 0.05)
    torch.testing.assert_close(model.log_theta, single.log_theta.expand(3, -1))
    batches = -(-int(data.target.sum()) // 32)
    for e in range(2):
        run_epoch(model, opt, data, 32, seed=e)
        run_epoch(single, opt1, data, 32, seed=e)
        for c in range(3):  # the tied clusters take PIIRL's steps
            torch.testing.assert_close(model.log_theta[c], single.log_theta[0], atol=1e-5, rtol=0)
    before = model.log_theta.detach().clone()
    saved = {k: v.clone() for k, v in model.state_dict().items()}
    run_epoch(model, opt, data, 32, seed=2)
    spread = float(model.log_theta.detach().std(0).mean())
    assert spread > 0.1, spread  # split: the clusters differ
    # Adam restarted at the split: its step count is this epoch's batches, not three epochs'.
    assert int(opt.state[model.log_theta]["step"]) == batches
    assert int(model.epochs_begun) == 3
    # Resumed from the state before epoch 3, the model splits the same way.
    again = PILIRL(scale, clusters=3, init_std=0.5, seed=4)
    again.load_state_dict(saved)
    torch.testing.assert_close(again.log_theta, before)
    run_epoch(again, make_optimizer(again, 0.05), data, 32, seed=2)
    torch.testing.assert_close(again.log_theta, model.log_theta)
    # A state saved before epochs_begun existed (its clusters started apart) never splits.
    legacy = {k: v for k, v in saved.items() if k != "epochs_begun"}
    old = PILIRL(scale, clusters=3, init_std=0.5, seed=4)
    old.load_state_dict(legacy)
    run_epoch(old, make_optimizer(old, 0.05), data, 32, seed=2)
    never = PILIRL(scale, clusters=3, init_std=0.5, seed=4, split_epoch=0)
    never.load_state_dict(saved)
    run_epoch(never, make_optimizer(never, 0.05), data, 32, seed=2)
    torch.testing.assert_close(old.log_theta, never.log_theta)
    # One cluster is never split: it stays PIIRL past the split epoch.
    one, ref = PILIRL(scale, clusters=1, seed=4), PIIRL(scale, seed=4)
    o1, o2 = make_optimizer(one, 0.05), make_optimizer(ref, 0.05)
    for e in range(3):
        run_epoch(one, o1, data, 32, seed=e)
        run_epoch(ref, o2, data, 32, seed=e)
    torch.testing.assert_close(one.log_theta, ref.log_theta, atol=1e-5, rtol=0)
    # split_epoch 0: the paper's start, every cluster apart from the first draw.
    apart = PILIRL(scale, clusters=3, init_std=0.5, seed=4, split_epoch=0)
    assert float(apart.log_theta.detach().std(0).mean()) > 0.1
    with pytest.raises(ValueError, match="split_epoch must be an integer >= 0, got -1"):
        PILIRL(scale, split_epoch=-1)
    with pytest.raises(ValueError, match="split_std must be > 0 to split the clusters"):
        PILIRL(scale, split_std=0.0)


def test_pilirl_situation_rule_takes_the_posterior_of_the_online_label() -> None:
    """The default online rule: the mean training posterior of each label (shrunk towards psi),
    which on two styles labelled 1 and 2 finds them, and drives better than the paper's rule."""
    rng = np.random.default_rng(3)
    data, _style, _ = _data(2, [_true_theta(rng, 1.0), _true_theta(rng, 1.0)], cycles=400)
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PILIRL(scale, clusters=2, init_std=1.0, seed=0)
    assert model.online_rule == "situation"
    optimizer = torch.optim.Adam(model.parameters(), lr=0.05)
    from dse.irl.train import run_epoch

    for e in range(15):
        run_epoch(model, optimizer, data, 32, seed=e)
    beta = model.posterior(data)  # the E-step of the next epoch: one M-step later
    rows = model.psi_by_situation
    torch.testing.assert_close(rows[2:], model.psi.expand(2, -1))  # labels without cycles
    assert rows[0].argmax() != rows[1].argmax() and rows[:2].max(1).values.min() > 0.7
    assert abs(float(rows[0, 0]) - float(beta[data.situation == 1, 0].mean())) < 0.1
    s = model.score(data)
    online = model.online_pass(data)["beta"]
    torch.testing.assert_close(online, rows[data.situation - 1])
    t = data.target
    assert float(s["optimal_distance"][t].mean()) <= float(s["optimal_distance_paper"][t].mean())
    assert float(s["ed"][t].mean()) < float(s["ed_paper"][t].mean())
    # A model file written before the rule existed loads, its psi in every row.
    state = {k: v for k, v in model.state_dict().items() if k != "psi_by_situation"}
    old = PILIRL(scale, clusters=2, online_rule="paper")
    old.load_state_dict(state)
    torch.testing.assert_close(old.psi_by_situation, model.psi.expand(4, -1))
    with pytest.raises(ValueError, match="online_rule must be one of"):
        PILIRL(scale, online_rule="sticky")


def _two_style_pilirl(theta_seed: int, model_seed: int, cycles: int, psi: list[float]):
    """Cycles of two random styles and an untrained PILIRL with the priors ``psi``."""
    rng = np.random.default_rng(theta_seed)
    data, _, _ = _data(3, [_true_theta(rng), _true_theta(rng)], cycles=cycles)
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PILIRL(scale, clusters=len(psi), seed=model_seed, online_rule="paper")
    with torch.no_grad():
        model.psi.copy_(torch.tensor(psi))
    return data, model


def test_pilirl_online_inference_follows_the_previous_optimal_policy() -> None:
    data, model = _two_style_pilirl(4, 1, 60, [0.5, 0.3, 0.2])
    log_theta = model.infer_log_theta(data)
    assert log_theta.shape == (60, 15) and torch.isfinite(log_theta).all()
    theta_c = model.log_theta.detach().exp()
    # The first cycle has no predecessor: the prior mixture.
    torch.testing.assert_close(log_theta[0].exp(), (model.psi[:, None] * theta_c).sum(0))
    # Cycle 1: beta from the optimal policy of cycle 0 under cycle 0's reward.
    f0, v0 = data.features[0], data.valid[0]
    theta0_raw = log_theta[0].exp() / model.feature_scale
    opt = int(torch.where(v0, -(f0 @ theta0_raw), torch.tensor(-torch.inf)).argmax())
    lp = torch.log_softmax(model.cluster_logits(f0[None], v0[None])[0], dim=-1)[:, opt]
    beta = torch.softmax(model.psi.log() + lp, 0)
    torch.testing.assert_close(log_theta[1].exp(), (beta[:, None] * theta_c).sum(0))


def test_pilirl_scores_are_those_of_the_mixtures_by_definition() -> None:
    """The fused evaluation pass (one set of cluster log-probabilities for every metric) against
    the definitions: ED and NLL under sum_c beta_c p(pi | theta_c), online and posterior beta."""
    data, model = _two_style_pilirl(5, 2, 300, [0.6, 0.3, 0.1])
    s = model.score(data)
    p_c = torch.softmax(model.cluster_logits(data.features, data.valid).double(), dim=-1)
    demo = data.demo_index.view(-1, 1, 1).expand(-1, 3, 1)
    posterior = model.posterior(data)
    for suffix, beta in (("", model.online_beta(data)), ("_posterior", posterior)):
        mix = (beta.double().unsqueeze(2) * p_c).sum(1)  # (n, P)
        ed = (mix * data.distance).sum(1)
        nll = -(beta.double() * p_c.gather(2, demo).squeeze(2)).sum(1).log()
        torch.testing.assert_close(s[f"ed{suffix}"].double(), ed, rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(s[f"nll{suffix}"].double(), nll, rtol=1e-5, atol=1e-5)
    theta = s["theta_raw"]
    value = torch.where(data.valid, -(data.features * theta.unsqueeze(1)).sum(-1), -torch.inf)
    best = value.max(1, keepdim=True).values
    chosen = value.gather(1, s["optimal"].view(-1, 1))
    torch.testing.assert_close(chosen, best, rtol=1e-5, atol=1e-5)  # argmax up to float ties
    torch.testing.assert_close(
        s["optimal_distance"], data.distance.gather(1, s["optimal"].view(-1, 1)).squeeze(1)
    )


def test_pidirl_history_is_the_mean_of_the_last_predictions() -> None:
    data, _, _ = _data(5, [np.ones(15)], cycles=12, policies=64, subset=32)
    data.prev[6] = -1  # a gap: cycle 6 starts a new chain
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PIDIRL(scale, torch.ones(8), subset=32, history=3, seed=0).eval()
    with torch.no_grad():
        raw = model(data.enc_features, data.enc_actions, data.enc_valid).exp()  # per input cycle
    got = model.infer_log_theta(data).exp()
    torch.testing.assert_close(got[0], raw[0])  # no predecessor: its own policy set
    torch.testing.assert_close(got[1], raw[0])  # theta_{k+1} = g(cycle k)
    torch.testing.assert_close(got[2], (raw[1] + raw[0]) / 2)
    torch.testing.assert_close(got[5], (raw[4] + raw[3] + raw[2]) / 3)
    torch.testing.assert_close(got[6], raw[6])
    torch.testing.assert_close(got[7], raw[6])
    h1 = model.infer_log_theta(data, history=1).exp()
    torch.testing.assert_close(h1[5], raw[4])


def test_set_encoder_is_permutation_invariant_and_the_conv_encoder_is_not() -> None:
    data, _, _ = _data(6, [np.ones(15)], cycles=4, policies=64, subset=64)
    scale = FeatureScale.from_features(data.features, data.valid)
    perm = torch.randperm(64, generator=torch.Generator().manual_seed(0))
    args = (data.enc_features, data.enc_actions, data.enc_valid)
    shuffled = tuple(a[:, perm] for a in args)
    s = PIDIRLSet(scale, torch.ones(8), subset=64).eval()
    c = PIDIRL(scale, torch.ones(8), subset=64).eval()
    with torch.no_grad():
        torch.testing.assert_close(s(*args), s(*shuffled), rtol=1e-5, atol=1e-5)
        assert not torch.allclose(c(*args), c(*shuffled))


def test_subset_rule_is_every_kth_policy_in_sampler_order() -> None:
    np.testing.assert_array_equal(subset_indices(1024, 256)[:4], [0, 4, 8, 12])
    np.testing.assert_array_equal(subset_indices(256, 256), np.arange(256))
    with pytest.raises(ValueError, match="exceeds the buffer's 128 policies"):
        subset_indices(128, 256)


def _child_indices(leaf: np.ndarray, branching: list[int]) -> np.ndarray:
    """(K, 4) child index at each tree level of leaves in depth-first order (level 0 first),
    written out here from the tree's layout (PolicyTree::parent: node / branching[level])."""
    out = np.empty((len(leaf), len(branching)), dtype=np.int64)
    node = leaf.copy()
    for level in range(len(branching) - 1, -1, -1):
        out[:, level] = node % branching[level]
        node = node // branching[level]
    return out


@pytest.mark.parametrize(
    ("policies", "subset"),
    [(1024, 256), (512, 256), (2048, 256), (4096, 256), (1024, 32), (256, 64), (64, 32)],
)
def test_stratified_subset_holds_every_child_of_every_level_equally_often(
    policies: int, subset: int
) -> None:
    branching = list(dse.PolicyTreeParams.branching_for(policies))
    sub = subset_indices(policies, subset, "stratified")
    assert sub.dtype == np.int64 and len(np.unique(sub)) == subset
    assert sub.min() >= 0 and sub.max() < policies
    child = _child_indices(sub, branching)
    for level, b in enumerate(branching):
        counts = np.bincount(child[:, level], minlength=b)
        np.testing.assert_array_equal(counts, np.full(b, subset // b), err_msg=f"level {level}")
    # What it fixes: the stride subset misses children of the last control point (only child 0
    # where P / K >= b_3).
    stride = _child_indices(subset_indices(policies, subset), branching)
    if policies > subset:
        assert len(set(stride[:, -1])) < branching[-1]
    np.testing.assert_array_equal(subset_indices(policies, subset, "stratified"), sub)


def test_stratified_subset_at_p1024_pairs_the_last_level_with_every_other() -> None:
    """P = 1024 = 8*8*4*4, K = 256: levels 0-2 as the stride subset (its order kept), the last
    control point's child takes all 4 values beside every child of each level above."""
    sub = subset_indices(1024, 256, "stratified")
    child = _child_indices(sub, [8, 8, 4, 4])
    stride = _child_indices(subset_indices(1024, 256), [8, 8, 4, 4])
    np.testing.assert_array_equal(child[:, :3], stride[:, :3])
    for level, b in enumerate([8, 8, 4]):
        assert len(set(zip(child[:, level], child[:, 3], strict=True))) == b * 4
    with pytest.raises(ValueError, match="rule must be one of"):
        subset_indices(1024, 256, "random")


def test_pidirl_refuses_data_of_another_subset_rule() -> None:
    data, _, _ = _data(8, [np.ones(15)], cycles=3, policies=64, subset=32)  # stride
    scale = FeatureScale.from_features(data.features, data.valid)
    model = PIDIRL(scale, torch.ones(8), subset=32, subset_rule="stratified").eval()
    with pytest.raises(ValueError, match="another subset than the model's 'stratified' rule"):
        model.infer_log_theta(data)
    data, _, _ = _data(8, [np.ones(15)], cycles=3, policies=64, subset=32, subset_rule="stratified")
    assert model.infer_log_theta(data).shape == (3, 15)


@pytest.mark.parametrize("kernel", [1, 3])
def test_conv_kernel_is_the_width_along_the_policy_axis(kernel: int) -> None:
    """Kernel 1 is per policy: changing one policy's input changes only its own column of the
    first convolution; kernel 3 also its two neighbours'."""
    scale = FeatureScale.ones()
    model = PIDIRL(scale, torch.ones(8), subset=32, kernel=kernel).eval()
    convs = [m for m in model.net.modules() if isinstance(m, torch.nn.Conv1d)]
    assert len(convs) == 10 and all(c.kernel_size == (kernel,) for c in convs)
    x = torch.rand((1, 24, 32))
    y = x.clone()
    y[0, :, 10] += 1.0
    with torch.no_grad():
        changed = (convs[0](x) - convs[0](y)).abs().sum(1)[0] > 0
    assert changed.nonzero().squeeze(1).tolist() == list(range(10 - kernel // 2, 11 + kernel // 2))
    with pytest.raises(ValueError, match="kernel must be one of"):
        PIDIRL(scale, torch.ones(8), subset=32, kernel=5)


# torch 2.13 deprecates torch.jit.script, but the C++ RewardEncoder (libtorch) loads TorchScript.
@pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
def test_encoders_compile_to_torchscript_with_equal_outputs() -> None:
    data, _, _ = _data(7, [np.ones(15)], cycles=3, policies=64, subset=32)
    scale = FeatureScale.from_features(data.features, data.valid)
    args = (data.enc_features, data.enc_actions, data.enc_valid)
    for cls in (PIDIRL, PIDIRLSet):
        model = cls(scale, torch.rand(8) + 0.5, subset=32).eval()
        scripted = torch.jit.script(model)
        with torch.no_grad():
            torch.testing.assert_close(scripted(*args), model(*args))


def test_encoders_fast_paths_equal_their_dense_definitions() -> None:
    """PairMean is AvgPool1d(2); the set encoder's packed pooling (phi on valid policies only)
    equals the dense masked mean + max over all K policies, whatever invalid rows hold."""
    from dse.irl.pidirl import PairMean, SetEncoder

    gen = torch.Generator().manual_seed(0)
    x = torch.randn((4, 32, 64), generator=gen)
    assert torch.equal(PairMean()(x), torch.nn.AvgPool1d(2)(x))
    net = SetEncoder()
    v = torch.rand((5, 64), generator=gen) < 0.5
    v[2] = False  # a cycle without any valid policy
    inp = torch.randn((5, 64, 24), generator=gen)
    inp[..., -1] = v.float()
    h = net.phi(inp)
    m = v.unsqueeze(-1)
    mean = torch.where(m, h, 0.0).sum(1) / m.sum(1).clamp(min=1)
    mx = torch.where(m, h, -1e4).amax(1)
    mx = torch.where(m.any(1), mx, 0.0)
    dense = net.rho(torch.cat([mean, mx], dim=-1))
    torch.testing.assert_close(net(inp), dense, rtol=1e-5, atol=1e-6)
    garbage = inp.clone()
    garbage[~v] = torch.randn(int((~v).sum()), 24, generator=gen)
    garbage[..., -1] = v.float()
    torch.testing.assert_close(net(garbage), net(inp))
