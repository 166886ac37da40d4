"""The attention actor's two passes: the fused, differentiable one (training) and the one
stepped in place for decisions (no gradient) compute the same equations."""

import numpy as np
import pytest
import torch

from atd3_sumo.models.actors import ActorSpec, AttentionActor, _tanh_in_place

SPECS = [ActorSpec(hidden_size=16),
         ActorSpec(architecture="attention-driver", hidden_size=16, driver_dim=3),
         ActorSpec(hidden_size=8, history_steps=4)]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: f"{s.architecture}-T{s.history_steps}")
def test_decision_pass_equals_training_pass(spec):
    torch.manual_seed(0)
    actor = AttentionActor(spec)
    states = torch.randn(257, 10, 3)
    z = torch.randn(257, spec.driver_dim) if spec.driver_dim else None
    args = (states,) if z is None else (states, z)
    accel_train, beta_train = actor(*args)
    assert accel_train.requires_grad  # the fused pass, which training differentiates
    with torch.inference_mode():
        accel, beta = actor(*args)
    assert not accel.requires_grad
    np.testing.assert_allclose(accel.numpy(), accel_train.detach().numpy(), atol=2e-6)
    np.testing.assert_allclose(beta.numpy(), beta_train.detach().numpy(), atol=2e-7)
    assert beta.shape == (257, spec.history_steps)
    np.testing.assert_allclose(beta.sum(dim=1).numpy(), 1.0, atol=1e-6)


def test_the_training_pass_carries_gradients_to_every_weight():
    actor = AttentionActor(SPECS[1])
    accel, beta = actor(torch.randn(32, 10, 3), torch.randn(32, 3))
    (accel.sum() + beta[:, 0].sum()).backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())


def test_the_unknown_driver_is_z_zero_in_both_passes():
    actor = AttentionActor(SPECS[1])
    states = torch.randn(5, 10, 3)
    with torch.no_grad():
        unknown, _ = actor(states)
        zero, _ = actor(states, torch.zeros(5, 3))
    torch.testing.assert_close(unknown, zero)


def test_tanh_in_place_is_tanh_written_into_its_argument():
    x = torch.linspace(-20, 20, 1001)
    expected = torch.tanh(x)
    out = _tanh_in_place(x)
    assert out.data_ptr() == x.data_ptr()
    torch.testing.assert_close(out, expected, atol=1.2e-7, rtol=0)
    strided = torch.linspace(-3, 3, 20).view(4, 5).T  # not contiguous: torch's own, in place
    expected = np.tanh(strided.numpy())
    assert not strided.is_contiguous()
    np.testing.assert_allclose(_tanh_in_place(strided).numpy(), expected, atol=1.2e-7)
