"""
The update direction of a torch optimizer per unit of learning rate, for the optimizer-aware AdaMa contributions.

The paper's Taylor expansion (Jiang & Lu, AAMAS 2023, Section 3) assumes plain SGD, where a parameter moves by
``-lr * grad``. Any of the optimizers here moves it by ``-lr * p`` instead, where ``p`` depends on the gradient
and on the optimizer's state (moments, momentum buffers, step count). :func:`update_direction` computes ``p``
for this step's gradients without applying it, so the contributions can be measured along the step the
optimizer will really take. For SGD without momentum or weight decay ``p`` is the gradient itself.
"""

from collections.abc import Callable
from typing import Any

import torch as th

__all__ = ["SUPPORTED_OPTIMIZERS", "update_direction"]


def _scalar(value: Any) -> float:
    return float(value.item()) if isinstance(value, th.Tensor) else float(value)


def _next_step(state: dict[str, Any]) -> float:
    """The step count the optimizer will use: the stored one plus 1, added in the stored dtype as torch does."""
    if "step" not in state:
        return 1.0
    step = state["step"]
    return _scalar(step + 1) if isinstance(step, th.Tensor) else float(step + 1)


def _state_or_zeros(state: dict[str, Any], key: str, param: th.Tensor) -> th.Tensor:
    """A buffer of the optimizer's state, or the zeros it starts from before the first step."""
    value = state.get(key)
    return th.zeros_like(param) if value is None else value


def _signed_gradient(grad: th.Tensor, param: th.Tensor, group: dict[str, Any], weight_decay: float) -> th.Tensor:
    """``±grad + weight_decay * param``: the gradient every optimizer here starts from (L2 weight decay)."""
    grad = -grad if group["maximize"] else grad.clone()
    if weight_decay != 0:
        grad = grad.add(param, alpha=weight_decay)
    return grad


def _sgd_direction(
    optimizer: th.optim.Optimizer, group: dict[str, Any], param: th.Tensor, grad: th.Tensor
) -> th.Tensor:
    momentum = _scalar(group["momentum"])
    dampening = _scalar(group["dampening"])
    grad = _signed_gradient(grad, param, group, _scalar(group["weight_decay"]))
    if momentum == 0:
        return grad
    buffer = optimizer.state.get(param, {}).get("momentum_buffer")
    # The first step starts the buffer at the gradient, without dampening.
    buffer = grad if buffer is None else buffer.mul(momentum).add_(grad, alpha=1 - dampening)
    return grad.add(buffer, alpha=momentum) if group["nesterov"] else buffer


def _adam_direction(
    optimizer: th.optim.Optimizer, group: dict[str, Any], param: th.Tensor, grad: th.Tensor
) -> th.Tensor:
    """Adam, AdamW: ``m_hat / (sqrt(v_hat) + eps)`` with this gradient folded in, plus ``wd * param`` if decoupled."""
    beta1, beta2 = (_scalar(beta) for beta in group["betas"])
    weight_decay = _scalar(group["weight_decay"])
    decoupled = group.get("decoupled_weight_decay", False)
    grad = _signed_gradient(grad, param, group, 0.0 if decoupled else weight_decay)
    state = optimizer.state.get(param, {})
    exp_avg = _state_or_zeros(state, "exp_avg", param)
    exp_avg_sq = _state_or_zeros(state, "exp_avg_sq", param)
    step = _next_step(state)

    exp_avg = exp_avg.lerp(grad, 1 - beta1)
    exp_avg_sq = exp_avg_sq.mul(beta2).addcmul_(grad, grad, value=1 - beta2)
    if group["amsgrad"]:
        exp_avg_sq = th.maximum(_state_or_zeros(state, "max_exp_avg_sq", param), exp_avg_sq)
    bias_correction1 = 1 - beta1**step
    bias_correction2 = 1 - beta2**step
    denom = (exp_avg_sq.sqrt() / bias_correction2**0.5).add_(_scalar(group["eps"]))
    direction = exp_avg.div(denom).div_(bias_correction1)
    if decoupled and weight_decay != 0:
        # AdamW first scales the parameter by (1 - lr * wd): that is -lr * (wd * param) of the step.
        direction.add_(param, alpha=weight_decay)
    return direction


def _rmsprop_direction(
    optimizer: th.optim.Optimizer, group: dict[str, Any], param: th.Tensor, grad: th.Tensor
) -> th.Tensor:
    alpha = _scalar(group["alpha"])
    momentum = _scalar(group["momentum"])
    grad = _signed_gradient(grad, param, group, _scalar(group["weight_decay"]))
    state = optimizer.state.get(param, {})
    square_avg = _state_or_zeros(state, "square_avg", param).mul(alpha).addcmul_(grad, grad, value=1 - alpha)
    if group["centered"]:
        grad_avg = _state_or_zeros(state, "grad_avg", param).lerp(grad, 1 - alpha)
        avg = square_avg.addcmul(grad_avg, grad_avg, value=-1).sqrt_()
    else:
        avg = square_avg.sqrt()
    avg = avg.add_(_scalar(group["eps"]))
    if momentum > 0:
        buffer = _state_or_zeros(state, "momentum_buffer", param)
        return buffer.mul(momentum).addcdiv_(grad, avg)
    return grad.div(avg)


def _adagrad_direction(
    optimizer: th.optim.Optimizer, group: dict[str, Any], param: th.Tensor, grad: th.Tensor
) -> th.Tensor:
    grad = _signed_gradient(grad, param, group, _scalar(group["weight_decay"]))
    state = optimizer.state.get(param, {})
    if "sum" in state:
        state_sum = state["sum"]
    else:
        state_sum = th.full_like(param, _scalar(optimizer.defaults["initial_accumulator_value"]))
    step = _next_step(state)
    std = state_sum.addcmul(grad, grad, value=1).sqrt_().add_(_scalar(group["eps"]))
    # The step is -lr / (1 + (step - 1) * lr_decay) * grad / std.
    return grad.div(std).div_(1 + (step - 1) * _scalar(group["lr_decay"]))


_DIRECTION_FUNCTIONS: dict[type[th.optim.Optimizer], Callable[..., th.Tensor]] = {
    th.optim.SGD: _sgd_direction,
    th.optim.Adam: _adam_direction,
    th.optim.AdamW: _adam_direction,
    th.optim.RMSprop: _rmsprop_direction,
    th.optim.Adagrad: _adagrad_direction,
}
SUPPORTED_OPTIMIZERS = tuple(_DIRECTION_FUNCTIONS)


def _check_reproducible(
    optimizer: th.optim.Optimizer, group: dict[str, Any], params: list[th.Tensor], grads: list[th.Tensor | None]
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
    direction_function = _DIRECTION_FUNCTIONS.get(type(optimizer))
    if direction_function is None:
        supported = ", ".join(f"th.optim.{cls.__name__}" for cls in SUPPORTED_OPTIMIZERS)
        raise ValueError(
            f"update_direction does not know the update of {type(optimizer).__name__}: supported optimizers are "
            f'{supported}. Use one of them, or direction="gradient" in the AdaMa controller to measure contributions '
            "along the gradient."
        )
    if not 0 <= group_index < len(optimizer.param_groups):
        raise ValueError(f"group_index must be in [0, {len(optimizer.param_groups)}), got {group_index}.")
    group = optimizer.param_groups[group_index]
    params = group["params"]
    grads = list(grads)
    if len(grads) != len(params):
        raise ValueError(
            f"Expected {len(params)} gradients (one per parameter of group {group_index}), got {len(grads)}."
        )
    _check_reproducible(optimizer, group, params, grads)
    with th.no_grad():
        return [
            th.zeros_like(param) if grad is None else direction_function(optimizer, group, param, grad.detach())
            for param, grad in zip(params, grads, strict=True)
        ]
