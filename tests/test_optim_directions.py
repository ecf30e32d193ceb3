"""update_direction predicts the step every supported optimizer takes, without touching its state or the parameters."""

from typing import Any

import pytest
import torch as th
from torch import nn

from sb3_adama.common.optim_directions import update_direction

LR = 0.1

CONFIGS: list[tuple[type[th.optim.Optimizer], dict[str, Any]]] = [
    (th.optim.SGD, {}),
    (th.optim.SGD, {"weight_decay": 0.1, "maximize": True}),
    (th.optim.SGD, {"momentum": 0.9}),
    (th.optim.SGD, {"momentum": 0.9, "dampening": 0.3, "weight_decay": 0.05}),
    (th.optim.SGD, {"momentum": 0.9, "nesterov": True, "weight_decay": 0.05, "maximize": True}),
    (th.optim.SGD, {"momentum": 0.5, "foreach": True}),
    (th.optim.Adam, {}),
    (th.optim.Adam, {"betas": (0.5, 0.9), "eps": 1e-3}),
    (th.optim.Adam, {"weight_decay": 0.1, "amsgrad": True}),
    (th.optim.Adam, {"weight_decay": 0.1, "maximize": True}),
    (th.optim.Adam, {"amsgrad": True, "maximize": True, "foreach": True}),
    (th.optim.Adam, {"weight_decay": 0.1, "decoupled_weight_decay": True}),
    (th.optim.Adam, {"fused": True, "weight_decay": 0.1}),
    (th.optim.AdamW, {}),
    (th.optim.AdamW, {"weight_decay": 0.3, "amsgrad": True}),
    (th.optim.AdamW, {"weight_decay": 0.3, "maximize": True, "betas": (0.8, 0.95), "eps": 1e-4}),
    (th.optim.RMSprop, {}),
    (th.optim.RMSprop, {"alpha": 0.9, "eps": 1e-4, "weight_decay": 0.1}),
    (th.optim.RMSprop, {"centered": True}),
    (th.optim.RMSprop, {"momentum": 0.9, "maximize": True}),
    (th.optim.RMSprop, {"centered": True, "momentum": 0.5, "weight_decay": 0.05, "foreach": True}),
    (th.optim.Adagrad, {}),
    (th.optim.Adagrad, {"lr_decay": 0.1, "initial_accumulator_value": 0.5}),
    (th.optim.Adagrad, {"weight_decay": 0.1, "eps": 1e-3, "maximize": True}),
    (th.optim.Adagrad, {"lr_decay": 0.05, "foreach": True}),
]


def _model() -> nn.Module:
    th.manual_seed(0)
    return nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 2)).double()


def _snapshot(optimizer: th.optim.Optimizer) -> dict[int, dict[str, Any]]:
    return {
        id(param): {key: value.clone() if isinstance(value, th.Tensor) else value for key, value in state.items()}
        for param, state in optimizer.state.items()
    }


def _assert_same_state(optimizer: th.optim.Optimizer, snapshot: dict[int, dict[str, Any]]) -> None:
    now = _snapshot(optimizer)
    assert now.keys() == snapshot.keys()
    for key, state in snapshot.items():
        assert now[key].keys() == state.keys()
        for name, value in state.items():
            if isinstance(value, th.Tensor):
                assert th.equal(now[key][name], value), name
            else:
                assert now[key][name] == value, name


def _check_three_steps(optimizer: th.optim.Optimizer, group_index: int, params: list[nn.Parameter]) -> None:
    generator = th.Generator().manual_seed(1)
    for _ in range(3):
        grads = [th.randn(p.shape, dtype=p.dtype, generator=generator) for p in params]
        before = [p.detach().clone() for p in params]
        snapshot = _snapshot(optimizer)
        grads_before = [g.clone() for g in grads]

        directions = update_direction(optimizer, group_index, grads)

        _assert_same_state(optimizer, snapshot)
        for p, b, g, g0 in zip(params, before, grads, grads_before, strict=True):
            assert th.equal(p, b) and th.equal(g, g0)
        for p, g in zip(params, grads, strict=True):
            p.grad = g
        optimizer.step()
        lr = optimizer.param_groups[group_index]["lr"]
        for p, b, direction in zip(params, before, directions, strict=True):
            assert direction.shape == p.shape and direction.dtype == p.dtype
            th.testing.assert_close(p.detach() - b, -lr * direction, rtol=1e-9, atol=1e-13)


@pytest.mark.parametrize(("optimizer_class", "kwargs"), CONFIGS, ids=lambda x: getattr(x, "__name__", str(x)))
def test_direction_predicts_step(optimizer_class: type[th.optim.Optimizer], kwargs: dict[str, Any]) -> None:
    params = list(_model().parameters())
    optimizer = optimizer_class(params, lr=LR, **kwargs)
    _check_three_steps(optimizer, 0, params)


def test_second_group_with_its_own_hyperparameters() -> None:
    model = _model()
    first, second = list(model[0].parameters()), list(model[2].parameters())
    optimizer = th.optim.Adam(
        [{"params": first}, {"params": second, "lr": 0.03, "betas": (0.7, 0.9), "weight_decay": 0.2}], lr=LR
    )
    first_before = [p.detach().clone() for p in first]
    _check_three_steps(optimizer, 1, second)
    # Only the second group had gradients: the first never moved.
    for p, b in zip(first, first_before, strict=True):
        assert th.equal(p, b)


def test_sgd_without_momentum_is_the_gradient() -> None:
    params = list(_model().parameters())
    optimizer = th.optim.SGD(params, lr=LR)
    grads = [th.randn_like(p) for p in params]
    for g, direction in zip(grads, update_direction(optimizer, 0, grads), strict=True):
        assert th.equal(direction, g)
        assert direction.data_ptr() != g.data_ptr()


def test_a_missing_gradient_has_zero_direction() -> None:
    params = list(_model().parameters())
    optimizer = th.optim.AdamW(params, lr=LR, weight_decay=0.5)
    grads = [th.randn_like(p) for p in params]
    grads[1] = None
    directions = update_direction(optimizer, 0, grads)
    assert th.equal(directions[1], th.zeros_like(params[1]))
    before = params[1].detach().clone()
    for p, g in zip(params, grads, strict=True):
        p.grad = g
    optimizer.step()
    # The optimizer skips a parameter without gradient, weight decay included.
    assert th.equal(params[1].detach(), before)


def test_no_state_is_created_before_the_first_step() -> None:
    params = list(_model().parameters())
    optimizer = th.optim.Adam(params, lr=LR)
    update_direction(optimizer, 0, [th.randn_like(p) for p in params])
    assert len(optimizer.state) == 0


@pytest.mark.parametrize(
    "optimizer_class", [th.optim.Adamax, th.optim.RAdam, th.optim.NAdam, th.optim.Rprop, th.optim.Adadelta]
)
def test_unknown_optimizer_raises(optimizer_class: type[th.optim.Optimizer]) -> None:
    params = list(_model().parameters())
    optimizer = optimizer_class(params)
    with pytest.raises(ValueError, match=r"SGD.*Adam.*AdamW.*RMSprop.*Adagrad.*direction=\"gradient\""):
        update_direction(optimizer, 0, [th.zeros_like(p) for p in params])


def test_subclass_raises() -> None:
    class MyAdam(th.optim.Adam):
        pass

    params = list(_model().parameters())
    with pytest.raises(ValueError, match="MyAdam"):
        update_direction(MyAdam(params), 0, [th.zeros_like(p) for p in params])


@pytest.mark.parametrize(
    ("optimizer_class", "flag"),
    [(th.optim.Adam, "differentiable"), (th.optim.RMSprop, "differentiable"), (th.optim.SGD, "differentiable")],
)
def test_unreproducible_flags_raise(optimizer_class: type[th.optim.Optimizer], flag: str) -> None:
    params = list(_model().parameters())
    optimizer = optimizer_class(params, lr=LR, **{flag: True})
    with pytest.raises(ValueError, match=flag):
        update_direction(optimizer, 0, [th.zeros_like(p) for p in params])


def test_capturable_raises() -> None:
    params = list(_model().parameters())
    optimizer = th.optim.Adam(params, lr=LR)
    # Setting the flag on the group: building a capturable Adam needs a CUDA device.
    optimizer.param_groups[0]["capturable"] = True
    with pytest.raises(ValueError, match="capturable"):
        update_direction(optimizer, 0, [th.zeros_like(p) for p in params])


def test_complex_parameters_raise() -> None:
    param = nn.Parameter(th.randn(3, dtype=th.complex128))
    with pytest.raises(ValueError, match="complex"):
        update_direction(th.optim.Adam([param]), 0, [th.randn_like(param)])


def test_bad_arguments_raise() -> None:
    params = list(_model().parameters())
    optimizer = th.optim.SGD(params, lr=LR)
    grads = [th.zeros_like(p) for p in params]
    with pytest.raises(ValueError, match="group_index"):
        update_direction(optimizer, 1, grads)
    with pytest.raises(ValueError, match="gradients"):
        update_direction(optimizer, 0, grads[:-1])
    with pytest.raises(ValueError, match="shape"):
        update_direction(optimizer, 0, [th.zeros(7, dtype=th.float64)] + grads[1:])
