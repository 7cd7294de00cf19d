"""Max-ent maths of dse.irl: the gradient identity (Eq. 2), masks, ED, feature normalisation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dse.irl import maths
from dse.irl.maths import FeatureScale


def _cycles(seed: int, batch: int, policies: int) -> tuple[torch.Tensor, ...]:
    g = torch.Generator().manual_seed(seed)
    features = torch.rand((batch, policies, 15), generator=g, dtype=torch.float64) * 3
    valid = torch.rand((batch, policies), generator=g) > 0.3
    demo = torch.randint(0, policies, (batch,), generator=g)
    valid[torch.arange(batch), demo] = True  # a demonstration is a valid policy
    features = torch.where(valid.unsqueeze(-1), features, torch.zeros_like(features))
    theta = torch.rand((batch, 15), generator=g, dtype=torch.float64) + 0.05
    distance = torch.rand((batch, policies), generator=g, dtype=torch.float64) * 2
    return theta, features, valid, demo, distance


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    batch=st.integers(1, 6),
    policies=st.integers(1, 40),
)
def test_autograd_gradient_equals_closed_form(seed: int, batch: int, policies: int) -> None:
    theta, features, valid, demo, _ = _cycles(seed, batch, policies)
    theta.requires_grad_(True)
    ll = maths.demo_log_likelihood(theta, features, valid, demo)
    (grad,) = torch.autograd.grad(ll.sum(), theta)
    closed = maths.log_likelihood_gradient(theta.detach(), features, valid, demo)
    torch.testing.assert_close(grad, closed, rtol=1e-9, atol=1e-10)
    # The loss -log p(pi^D) descends along f_D - E_p[f].
    (g_loss,) = torch.autograd.grad(maths.nll(theta, features, valid, demo).sum(), theta)
    torch.testing.assert_close(g_loss, -closed, rtol=1e-9, atol=1e-10)


def test_invalid_policies_are_out_of_softmax_expectation_and_argmax() -> None:
    theta, features, valid, _, distance = _cycles(3, 4, 30)
    p = maths.probs(theta, features, valid)
    assert torch.all(p[~valid] == 0)
    torch.testing.assert_close(p.sum(-1), torch.ones(4, dtype=p.dtype))
    # Whatever (finite) values invalid policies hold, nothing changes; inf distances there too.
    f2 = torch.where(valid.unsqueeze(-1), features, torch.full_like(features, -1e6))
    d2 = torch.where(valid, distance, torch.full_like(distance, float("inf")))
    torch.testing.assert_close(maths.probs(theta, f2, valid), p)
    ed = maths.expected_distance(theta, features, valid, distance)
    torch.testing.assert_close(maths.expected_distance(theta, f2, valid, d2), ed)
    assert torch.all(valid[torch.arange(4), maths.optimal_index(theta, f2, valid)])


def test_expected_distance_and_nll_match_numpy() -> None:
    theta, features, valid, demo, distance = _cycles(11, 3, 25)
    th, f, v, d = (x.numpy() for x in (theta, features, valid, distance))
    logits = np.where(v, -np.einsum("bpf,bf->bp", f, th), -np.inf)
    p = np.exp(logits - logits.max(1, keepdims=True))
    p /= p.sum(1, keepdims=True)
    np.testing.assert_allclose(
        maths.expected_distance(theta, features, valid, distance), (p * d).sum(1)
    )
    np.testing.assert_allclose(
        maths.nll(theta, features, valid, demo), -np.log(p[np.arange(3), demo.numpy()])
    )
    np.testing.assert_array_equal(maths.optimal_index(theta, features, valid), logits.argmax(1))


def test_one_theta_broadcasts_over_the_batch() -> None:
    theta, features, valid, _, _ = _cycles(5, 4, 10)
    one = theta[0]
    torch.testing.assert_close(
        maths.log_probs(one, features, valid), maths.log_probs(one.expand(4, -1), features, valid)
    )


def test_feature_scale_converts_theta_exactly_to_raw_features() -> None:
    g = torch.Generator().manual_seed(0)
    raw = torch.rand((20, 50, 15), generator=g) * (10.0 ** torch.linspace(-4, 3, 15))
    valid = torch.rand((20, 50), generator=g) > 0.2
    raw = torch.where(valid.unsqueeze(-1), raw, torch.zeros_like(raw))
    raw[..., 9] = 0.0  # a feature that never varies gets scale 1
    scale = FeatureScale.from_features(raw, valid)
    s = np.asarray(scale.scale)
    assert s[9] == 1.0 and np.all(s > 0)
    # Within-cycle spread is O(1) after normalising.
    normed = raw / scale.tensor()
    assert 0.1 < float(normed[valid][:, 3].std()) < 10
    theta_norm = torch.rand(15, generator=g) + 0.1
    theta_raw = scale.theta_raw(theta_norm)
    torch.testing.assert_close(
        maths.masked_logits(theta_norm, normed, valid).masked_fill(~valid, 0),
        maths.masked_logits(theta_raw, raw, valid).masked_fill(~valid, 0),
        rtol=1e-5,
        atol=1e-4,
    )
    torch.testing.assert_close(scale.theta_norm(theta_raw), theta_norm)


def test_bad_shapes_and_scales_raise() -> None:
    theta, features, valid, _, _ = _cycles(1, 2, 5)
    with pytest.raises(ValueError, match=r"features must have shape \(B, P, 15\)"):
        maths.log_probs(theta, features[..., :14], valid)
    with pytest.raises(ValueError, match="valid must be a bool tensor"):
        maths.log_probs(theta, features, valid.float())
    with pytest.raises(ValueError, match="theta must have shape"):
        maths.log_probs(theta[:, :3], features, valid)
    with pytest.raises(ValueError, match="15 positive finite values"):
        FeatureScale(tuple([1.0] * 14 + [0.0]))
    with pytest.raises(ValueError, match="15 positive finite values"):
        FeatureScale(tuple([1.0] * 14 + [float("nan")]))
