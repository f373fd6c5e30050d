"""npcskills' Adam steps bit for bit as torch.optim.Adam does, and shares its state_dict."""

from __future__ import annotations

import io

import pytest
import torch

from npcskills.networks import EnsembleMLP
from npcskills.train.adam import Adam


def _pair(seed: int) -> tuple[EnsembleMLP, EnsembleMLP]:
    torch.manual_seed(seed)
    a = EnsembleMLP(3, 6, [16, 16], 1)
    b = EnsembleMLP(3, 6, [16, 16], 1)
    b.load_state_dict(a.state_dict())
    return a, b


def _step(net: EnsembleMLP, opt: Adam | torch.optim.Adam, x: torch.Tensor, lr: float,
          skip_last: bool) -> None:
    for group in opt.param_groups:
        group["lr"] = lr
    opt.zero_grad(set_to_none=True)
    net(x).square().mean().backward()
    if skip_last:  # a parameter with no gradient this step: neither optimiser moves it
        list(net.parameters())[-1].grad = None
    opt.step()


def _same(a: EnsembleMLP, b: EnsembleMLP) -> bool:
    return all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))


def test_steps_are_bit_identical_to_torch_adam() -> None:
    ours_net, torch_net = _pair(0)
    ours = Adam(ours_net.parameters(), lr=1e-3)
    theirs = torch.optim.Adam(torch_net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(1)
    for k in range(60):
        x = torch.randn(3, 32, 6, generator=g) * (1 + k % 5)
        lr = 3e-3 / (1 + k)  # the trainer changes the rate between steps
        _step(ours_net, ours, x, lr, skip_last=k < 3 or k % 7 == 0)
        _step(torch_net, theirs, x, lr, skip_last=k < 3 or k % 7 == 0)
        assert _same(ours_net, torch_net), f"step {k}"
    assert not _same(ours_net, _pair(0)[0])  # it did move the weights


def test_state_dicts_cross_over_both_ways() -> None:
    """A checkpoint written with either optimiser resumes with the other, exactly."""
    g = torch.Generator().manual_seed(2)
    xs = [torch.randn(3, 16, 6, generator=g) for _ in range(20)]
    for first, second in ((Adam, torch.optim.Adam), (torch.optim.Adam, Adam)):
        net, reference = _pair(3)
        opt, ref_opt = first(net.parameters(), lr=1e-3), first(reference.parameters(), lr=1e-3)
        for x in xs[:10]:
            _step(net, opt, x, 1e-3, False)
            _step(reference, ref_opt, x, 1e-3, False)
        buffer = io.BytesIO()
        torch.save(opt.state_dict(), buffer)
        buffer.seek(0)
        resumed = second(net.parameters(), lr=0.5)
        resumed.load_state_dict(torch.load(buffer, weights_only=True))
        for x in xs[10:]:
            _step(net, resumed, x, 1e-3, False)
            _step(reference, ref_opt, x, 1e-3, False)
        assert _same(net, reference), first.__name__
    assert Adam(net.parameters(), lr=1e-3).state_dict()["param_groups"] == \
        torch.optim.Adam(net.parameters(), lr=1e-3).state_dict()["param_groups"]


def test_a_state_for_other_parameters_or_settings_is_refused() -> None:
    net, other = _pair(4)
    small = EnsembleMLP(3, 6, [16, 8], 1)  # as many tensors, other shapes
    saved = torch.optim.Adam(small.parameters(), lr=1e-3)
    small(torch.zeros(3, 1, 6)).sum().backward()
    saved.step()
    with pytest.raises(RuntimeError, match="does not fit"):
        Adam(net.parameters(), lr=1e-3).load_state_dict(saved.state_dict())
    with pytest.raises(ValueError, match="other parameters"):
        Adam(list(net.parameters())[:2], lr=1e-3).load_state_dict(
            torch.optim.Adam(net.parameters(), lr=1e-3).state_dict())
    with pytest.raises(ValueError, match="defaults"):
        Adam(net.parameters(), lr=1e-3).load_state_dict(
            torch.optim.Adam(other.parameters(), lr=1e-3, weight_decay=0.1).state_dict())
    with pytest.raises(ValueError, match="set_to_none"):
        Adam(net.parameters(), lr=1e-3).zero_grad(set_to_none=False)
