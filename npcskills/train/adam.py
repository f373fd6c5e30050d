"""Adam as ``torch.optim.Adam`` computes it at the trainer's settings, without ``torch.optim``.

``torch.optim.Optimizer`` wraps ``add_param_group``, ``zero_grad`` and ``step`` in
``torch._disable_dynamo``, which imports ``torch._dynamo`` on the first call: 1.4-2.0 s of
every training process on this project's 2-core machine, before any step (the runner
quickstart trains for about a minute), and each step then passes through its hooks and
wrappers. This class runs the same tensor operations in the same order as torch's
``_single_tensor_adam``, the path ``torch.optim.Adam`` takes for CPU tensors at its defaults
(no weight decay, amsgrad, maximize, foreach or fused), so every step is bit-identical to
it (tests/test_adam.py checks both against each other), and its ``state_dict`` has torch's
layout, so a checkpoint written with either resumes with the other.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch import Tensor

DEFAULTS: dict[str, Any] = {
    "betas": (0.9, 0.999), "eps": 1e-8, "weight_decay": 0, "amsgrad": False,
    "maximize": False, "foreach": None, "capturable": False, "differentiable": False,
    "fused": None, "decoupled_weight_decay": False,
}
"""torch.optim.Adam's parameter-group entries at its defaults (its state_dict's layout)."""


class Adam:
    """One parameter group, torch's defaults but the learning rate, which ``param_groups[0]
    ["lr"]`` sets before a step (as :meth:`TrainerState.apply` does)."""

    def __init__(self, params: Iterable[Tensor], lr: float) -> None:
        self.params = list(params)
        self.param_groups: list[dict[str, Any]] = [{"params": self.params, "lr": lr, **DEFAULTS}]
        self.state: dict[int, dict[str, Tensor]] = {}

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Drop every gradient (torch's default, ``set_to_none``; the only form used)."""
        if not set_to_none:
            raise ValueError("Adam.zero_grad keeps no zeroed gradients: set_to_none only")
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """One step of every parameter that has a gradient (torch skips the others, and
        starts a parameter's state at its first gradient)."""
        group = self.param_groups[0]
        lr, (beta1, beta2), eps = float(group["lr"]), group["betas"], group["eps"]
        for i, param in enumerate(self.params):
            grad = param.grad
            if grad is None:
                continue
            state = self.state.get(i)
            if state is None:
                state = self.state[i] = {
                    "step": torch.tensor(0.0, dtype=torch.float32),
                    "exp_avg": torch.zeros_like(param, memory_format=torch.preserve_format),
                    "exp_avg_sq": torch.zeros_like(param, memory_format=torch.preserve_format),
                }
            step_t, exp_avg, exp_avg_sq = state["step"], state["exp_avg"], state["exp_avg_sq"]
            step_t += 1
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step = step_t.item()
            bias_correction1 = 1 - beta1**step
            bias_correction2 = 1 - beta2**step
            step_size = lr / bias_correction1
            bias_correction2_sqrt = bias_correction2**0.5
            denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(eps)
            param.addcdiv_(exp_avg, denom, value=-step_size)

    def state_dict(self) -> dict[str, Any]:
        """torch.optim's layout: ``state`` by parameter index, one group naming the indices."""
        group = {k: v for k, v in self.param_groups[0].items() if k != "params"}
        return {"state": {i: dict(s) for i, s in self.state.items()},
                "param_groups": [{**group, "params": list(range(len(self.params)))}]}

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict` (this class's or torch.optim.Adam's, one group);
        ``ValueError`` where it is another optimiser's or for other parameters."""
        groups = saved["param_groups"]
        if len(groups) != 1 or len(groups[0]["params"]) != len(self.params):
            raise ValueError("the optimiser state is for other parameters")
        if any(groups[0].get(k, v) != v for k, v in DEFAULTS.items() if k != "betas") or \
                tuple(groups[0].get("betas", DEFAULTS["betas"])) != DEFAULTS["betas"]:
            raise ValueError("the optimiser state is not Adam's at torch's defaults")
        state: dict[int, dict[str, Tensor]] = {}
        for key, entry in saved["state"].items():
            i = int(key)
            if not 0 <= i < len(self.params):
                raise ValueError(f"the optimiser state names parameter {key}, "
                                 f"of {len(self.params)}")
            param = self.params[i]
            moments = {k: entry[k] for k in ("exp_avg", "exp_avg_sq")}
            if any(m.shape != param.shape for m in moments.values()):
                raise RuntimeError(f"the optimiser state of parameter {i} does not fit it")
            state[i] = {"step": entry["step"].detach().to(torch.float32).clone(),
                        **{k: m.detach().to(param.dtype).clone() for k, m in moments.items()}}
        self.param_groups[0]["lr"] = groups[0]["lr"]
        self.state = state
