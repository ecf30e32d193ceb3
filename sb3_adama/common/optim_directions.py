"""
The update direction of a torch optimizer per unit of learning rate, for the optimizer-aware AdaMa contributions.

The paper's Taylor expansion (Jiang & Lu, AAMAS 2023, Section 3) assumes plain SGD, where a parameter moves by
``-lr * grad``. Any of the optimizers here moves it by ``-lr * p`` instead, where ``p`` depends on the gradient
and on the optimizer's state (moments, momentum buffers, step count). :func:`update_direction` computes ``p``
for this step's gradients without applying it, so the contributions can be measured along the step the
optimizer will really take. For SGD without momentum or weight decay ``p`` is the gradient itself.

Each optimizer kind has one small function working on lists of tensors with ``torch._foreach_*`` operations:
MADDPG calls it once per gradient step for the critic and once for all actors together, on the hot path.
"""

from collections.abc import Callable, Sequence
from typing import Any

import torch as th

from sb3_adama.common.utils import is_plain_sgd

__all__ = ["SUPPORTED_OPTIMIZERS", "update_direction", "update_directions"]

Tensors = list[th.Tensor]


def _scalar(value: Any) -> float:
    return float(value.item()) if isinstance(value, th.Tensor) else float(value)


def _next_step(state: dict[str, Any]) -> float:
    """The step count the optimizer will use: the stored one plus 1, added in the stored dtype as torch does."""
    if "step" not in state:
        return 1.0
    step = state["step"]
    return _scalar(step + 1) if isinstance(step, th.Tensor) else float(step + 1)


def _buffers(states: list[dict[str, Any]], key: str, like: Tensors) -> Tensors:
    """A buffer of the optimizer's state per parameter, or the zeros it starts from before the first step."""
    return [state[key] if key in state else th.zeros_like(x) for state, x in zip(states, like)]


def _signed_gradients(grads: Tensors, params: Tensors, group: dict[str, Any], weight_decay: float) -> Tensors:
    """``±grad + weight_decay * param`` as new tensors: the gradient every optimizer here starts from."""
    grads = th._foreach_neg(grads) if group["maximize"] else [grad.clone() for grad in grads]
    if weight_decay != 0:
        th._foreach_add_(grads, params, alpha=weight_decay)
    return grads


def _sgd(optimizer: th.optim.Optimizer, group: dict[str, Any], params: Tensors, grads: Tensors, states) -> Tensors:
    momentum, dampening = _scalar(group["momentum"]), _scalar(group["dampening"])
    grads = _signed_gradients(grads, params, group, _scalar(group["weight_decay"]))
    if momentum == 0:
        return grads
    # The first step starts the buffer at the gradient, without dampening.
    buffers = []
    for state, grad in zip(states, grads):
        buffer = state.get("momentum_buffer")
        buffers.append(grad.clone() if buffer is None else buffer.mul(momentum).add_(grad, alpha=1 - dampening))
    if group["nesterov"]:
        th._foreach_add_(grads, buffers, alpha=momentum)
        return grads
    return buffers


def _adam(optimizer: th.optim.Optimizer, group: dict[str, Any], params: Tensors, grads: Tensors, states) -> Tensors:
    """Adam, AdamW: ``m_hat / (sqrt(v_hat) + eps)`` with this gradient folded in, plus ``wd * param`` if decoupled."""
    beta1, beta2 = (_scalar(beta) for beta in group["betas"])
    weight_decay = _scalar(group["weight_decay"])
    decoupled = group.get("decoupled_weight_decay", False) or isinstance(optimizer, th.optim.AdamW)
    grads = _signed_gradients(grads, params, group, 0.0 if decoupled else weight_decay)
    steps = [_next_step(state) for state in states]

    exp_avg = th._foreach_lerp(_buffers(states, "exp_avg", grads), grads, 1 - beta1)
    exp_avg_sq = th._foreach_mul(_buffers(states, "exp_avg_sq", grads), beta2)
    th._foreach_addcmul_(exp_avg_sq, grads, grads, value=1 - beta2)
    if group["amsgrad"]:
        exp_avg_sq = th._foreach_maximum(_buffers(states, "max_exp_avg_sq", grads), exp_avg_sq)
    denom = th._foreach_sqrt(exp_avg_sq)
    th._foreach_div_(denom, [(1 - beta2**step) ** 0.5 for step in steps])
    th._foreach_add_(denom, _scalar(group["eps"]))
    directions = th._foreach_div(exp_avg, denom)
    th._foreach_div_(directions, [1 - beta1**step for step in steps])
    if decoupled and weight_decay != 0:
        # AdamW first scales the parameter by (1 - lr * wd): that is -lr * (wd * param) of the step.
        th._foreach_add_(directions, params, alpha=weight_decay)
    return directions


def _rmsprop(optimizer: th.optim.Optimizer, group: dict[str, Any], params: Tensors, grads: Tensors, states) -> Tensors:
    alpha, momentum = _scalar(group["alpha"]), _scalar(group["momentum"])
    grads = _signed_gradients(grads, params, group, _scalar(group["weight_decay"]))
    square_avg = th._foreach_mul(_buffers(states, "square_avg", grads), alpha)
    th._foreach_addcmul_(square_avg, grads, grads, value=1 - alpha)
    if group["centered"]:
        grad_avg = th._foreach_lerp(_buffers(states, "grad_avg", grads), grads, 1 - alpha)
        th._foreach_addcmul_(square_avg, grad_avg, grad_avg, value=-1)
    avg = th._foreach_sqrt(square_avg)
    th._foreach_add_(avg, _scalar(group["eps"]))
    if momentum > 0:
        buffers = th._foreach_mul(_buffers(states, "momentum_buffer", grads), momentum)
        th._foreach_addcdiv_(buffers, grads, avg)
        return buffers
    return th._foreach_div(grads, avg)


def _adagrad(optimizer: th.optim.Optimizer, group: dict[str, Any], params: Tensors, grads: Tensors, states) -> Tensors:
    grads = _signed_gradients(grads, params, group, _scalar(group["weight_decay"]))
    initial = _scalar(optimizer.defaults["initial_accumulator_value"])
    sums = [state["sum"] if "sum" in state else th.full_like(grad, initial) for state, grad in zip(states, grads)]
    std = th._foreach_addcmul(sums, grads, grads, value=1)
    th._foreach_sqrt_(std)
    th._foreach_add_(std, _scalar(group["eps"]))
    directions = th._foreach_div(grads, std)
    # The step is -lr / (1 + (step - 1) * lr_decay) * grad / std.
    lr_decay = _scalar(group["lr_decay"])
    th._foreach_div_(directions, [1 + (_next_step(state) - 1) * lr_decay for state in states])
    return directions


_DIRECTION_FUNCTIONS: dict[type[th.optim.Optimizer], Callable[..., Tensors]] = {
    th.optim.SGD: _sgd,
    th.optim.Adam: _adam,
    th.optim.AdamW: _adam,
    th.optim.RMSprop: _rmsprop,
    th.optim.Adagrad: _adagrad,
}
SUPPORTED_OPTIMIZERS = tuple(_DIRECTION_FUNCTIONS)


def _check_reproducible(
    optimizer: th.optim.Optimizer, group: dict[str, Any], params: Tensors, grads: list[th.Tensor | None]
) -> None:
    name = type(optimizer).__name__
    for flag in ("differentiable", "capturable"):
        if group.get(flag, False):
            raise ValueError(
                f"update_direction does not support {name}({flag}=True): create the optimizer with {flag}=False, "
                'or use direction="gradient" in the AdaMa controller.'
            )
    for param, grad in zip(params, grads, strict=True):
        if grad is None:
            continue
        if th.is_complex(param) or th.is_complex(grad):
            raise ValueError(
                "update_direction does not support complex parameters: "
                'use direction="gradient" in the AdaMa controller.'
            )
        if grad.is_sparse:
            raise ValueError(
                'update_direction does not support sparse gradients: use direction="gradient" in the AdaMa controller.'
            )
        if grad.shape != param.shape:
            raise ValueError(
                f"A gradient of shape {tuple(grad.shape)} was given for a parameter of shape {tuple(param.shape)}."
            )


def check_supported(optimizer: th.optim.Optimizer) -> None:
    """
    :raises ValueError: :func:`update_direction` does not know ``optimizer``'s update (said when a model is built,
        not at its first gradient step)
    """
    _direction_function(optimizer)


def _direction_function(optimizer: th.optim.Optimizer) -> Callable[..., Tensors]:
    direction_function = _DIRECTION_FUNCTIONS.get(type(optimizer))
    if direction_function is None:
        supported = ", ".join(f"th.optim.{cls.__name__}" for cls in SUPPORTED_OPTIMIZERS)
        raise ValueError(
            f"update_direction does not know the update of {type(optimizer).__name__}: supported optimizers are "
            f'{supported}. Use one of them, or direction="gradient" in the AdaMa controller to measure contributions '
            "along the gradient."
        )
    return direction_function


def _hyperparameters(group: dict[str, Any]) -> tuple:
    """What the direction depends on besides the tensors: everything in the group but its params and rate."""
    return tuple(sorted((key, repr(value)) for key, value in group.items() if key not in ("params", "lr")))


def _merged_state(states: list[dict[str, Any]], params: Tensors) -> dict[str, Any] | None:
    """The states of several parameters as the state of one flat parameter, or None where they cannot merge."""
    keys = set(states[0])
    if any(set(state) != keys for state in states):
        return None
    merged: dict[str, Any] = {}
    for key in keys:
        values = [state[key] for state in states]
        if all(v is None for v in values):
            merged[key] = None
        elif any(v is None for v in values):
            return None
        elif all(isinstance(v, th.Tensor) and v.shape == p.shape for v, p in zip(values, params)):
            merged[key] = th.cat([v.reshape(-1) for v in values])
        elif all(_scalar(v) == _scalar(values[0]) for v in values):
            merged[key] = values[0]  # the step count, shared by every parameter
        else:
            return None
    return merged




def _flat_directions(direction_function, optimizer, group, params: Tensors, grads: Tensors, states) -> Tensors:
    """
    Run ``direction_function`` on all tensors concatenated into one: a few large operations instead of a few
    per tensor, which is what costs on small networks. Falls back to the list of tensors when their states
    differ in kind or step count, or their dtypes or devices differ.
    """
    if is_plain_sgd(optimizer, group):
        # The paper's case: the direction is the gradient itself (copied, so callers may modify it).
        return [grad.clone() for grad in grads]
    merged = _merged_state(states, params) if len(params) > 1 else None
    same_kind = all(p.dtype == params[0].dtype and p.device == params[0].device for p in params)
    if merged is None or not same_kind:
        return direction_function(optimizer, group, params, grads, states)
    flat_grad = th.cat([g.reshape(-1) for g in grads])
    # The parameters enter only through weight decay: concatenate them only then.
    uses_params = _scalar(group.get("weight_decay", 0.0)) != 0
    flat_param = th.cat([p.reshape(-1) for p in params]) if uses_params else flat_grad  # (unused then)
    (flat,) = direction_function(optimizer, group, [flat_param], [flat_grad], [merged])
    return [chunk.view_as(p) for chunk, p in zip(th.split(flat, [p.numel() for p in params]), params)]


def _compute(
    optimizer: th.optim.Optimizer, grads_by_index: dict[int, Sequence[th.Tensor | None]]
) -> dict[int, list[th.Tensor]]:
    """Directions for the given groups; groups with the same hyperparameters go through one vectorised pass."""
    direction_function = _direction_function(optimizer)
    batches: dict[tuple, list[int]] = {}
    for index, grads in grads_by_index.items():
        if not 0 <= index < len(optimizer.param_groups):
            raise ValueError(f"group_index must be in [0, {len(optimizer.param_groups)}), got {index}.")
        group = optimizer.param_groups[index]
        if len(grads) != len(group["params"]):
            raise ValueError(
                f"Expected {len(group['params'])} gradients (one per parameter of group {index}), got {len(grads)}."
            )
        _check_reproducible(optimizer, group, group["params"], list(grads))
        batches.setdefault(_hyperparameters(group), []).append(index)

    out: dict[int, list[th.Tensor]] = {}
    with th.no_grad():
        for indices in batches.values():
            entries = []
            for i in indices:
                out[i] = []
                for k, (param, grad) in enumerate(zip(optimizer.param_groups[i]["params"], grads_by_index[i])):
                    # A missing gradient means the step skips the parameter: its direction is zero.
                    out[i].append(th.zeros_like(param) if grad is None else param)
                    if grad is not None:
                        entries.append((i, k, param, grad.detach()))
            if not entries:
                continue
            params = [param for _, _, param, _ in entries]
            states = [optimizer.state.get(param, {}) for param in params]
            group = optimizer.param_groups[indices[0]]
            grads = [g for *_, g in entries]
            directions = _flat_directions(direction_function, optimizer, group, params, grads, states)
            for (i, k, _, _), direction in zip(entries, directions):
                out[i][k] = direction
    return out


def update_direction(optimizer: th.optim.Optimizer, group_index: int, grads: list[th.Tensor | None]) -> list[th.Tensor]:
    """
    The optimizer's update direction per unit of learning rate for the given gradients: the tensors ``p`` such
    that ``optimizer.step()``, with ``grads`` as the ``.grad`` of the group's parameters, would change each
    parameter by ``-lr * p``, ``lr`` being the group's learning rate. The optimizer's state and the parameters
    are left untouched. Supports SGD, Adam, AdamW, RMSprop and Adagrad with all their options except
    ``differentiable``, ``capturable``, complex parameters and sparse gradients.

    :param optimizer: the optimizer that will take the step (exactly one of the supported classes, not a subclass,
        whose ``step`` could differ)
    :param group_index: index of the parameter group in ``optimizer.param_groups``
    :param grads: one gradient per parameter of ``optimizer.param_groups[group_index]["params"]``, in that order;
        ``None`` for a parameter the step skips (its direction is zero)
    :return: one direction tensor per parameter, new tensors that share no memory with the inputs
    """
    return _compute(optimizer, {group_index: list(grads)})[group_index]


def update_directions(
    optimizer: th.optim.Optimizer, grads_by_group: Sequence[Sequence[th.Tensor | None]]
) -> list[list[th.Tensor]]:
    """
    :func:`update_direction` for every parameter group at once (MADDPG's actors: one group per agent).

    :param optimizer: the optimizer that will take the step
    :param grads_by_group: for each of ``optimizer.param_groups``, in order, one gradient per parameter
    :return: for each group, one direction tensor per parameter
    """
    if len(grads_by_group) != len(optimizer.param_groups):
        raise ValueError(
            f"Expected gradients for {len(optimizer.param_groups)} parameter groups, got {len(grads_by_group)}."
        )
    out = _compute(optimizer, dict(enumerate(grads_by_group)))
    return [out[index] for index in range(len(grads_by_group))]
