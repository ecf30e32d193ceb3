"""Cost of one MADDPG gradient step under each learning-rate controller, as ratios measured in one run.

    python benchmarks/gradient_step.py            # the paper's settings: batch 1024, MLP 64x64, N = 2..16
    python benchmarks/gradient_step.py --quick    # fewer repeats

Prints a markdown table: milliseconds per gradient step, the ratio to a fixed-rate step with the same
optimizer and critic activation, and milliseconds per agent. Controllers: fixed rates, AdaMa order 1,
lookahead, order 2 with a smooth (tanh) critic and order 2 with a ReLU critic (whose Hessian term is exactly
zero and skipped). Repeats are interleaved so that drifts of the machine hit every variant alike.
"""

import argparse
import time
import warnings

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_adama import MADDPG, AdaMa, FixedLR
from sb3_adama.envs.layout import make_agent_layout

OBS_PER_AGENT, ACTION_PER_AGENT = 16, 2


def build(n_agents: int, controller, activation, optimizer, batch_size: int) -> MADDPG:
    """A model without an env (only the spaces and layout matter), its buffer filled with random transitions."""
    obs_space = spaces.Box(-np.inf, np.inf, (n_agents * OBS_PER_AGENT,), np.float32)
    act_space = spaces.Box(-1, 1, (n_agents * ACTION_PER_AGENT,), np.float32)
    layout = make_agent_layout(
        [f"agent_{i}" for i in range(n_agents)], [OBS_PER_AGENT] * n_agents, [ACTION_PER_AGENT] * n_agents
    )
    model = MADDPG(
        "MlpPolicy",
        None,
        lr_controller=controller,
        batch_size=batch_size,
        buffer_size=10_000,
        policy_kwargs=dict(agent_layout=layout, activation_fn=activation, optimizer_class=optimizer),
        seed=0,
        device="cpu",
        _init_setup_model=False,
    )
    model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model._setup_model()
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    for _ in range(4096):
        model.replay_buffer.add(
            rng.standard_normal((1, obs_space.shape[0])).astype(np.float32),
            rng.standard_normal((1, obs_space.shape[0])).astype(np.float32),
            rng.uniform(-1, 1, (1, act_space.shape[0])).astype(np.float32),
            rng.standard_normal(1).astype(np.float32),
            np.zeros(1),
            [{}],
        )
    return model


VARIANTS = {
    "fixed (ReLU)": (lambda: FixedLR(0.01, 0.01), th.nn.ReLU, "fixed (ReLU)"),
    "order 1 (ReLU)": (lambda: AdaMa(l=0.02, m=1.0, order=1), th.nn.ReLU, "fixed (ReLU)"),
    "lookahead (ReLU)": (lambda: AdaMa(l=0.02, m=1.0, order="lookahead"), th.nn.ReLU, "fixed (ReLU)"),
    "order 2 (ReLU, Hessian term skipped)": (lambda: AdaMa(l=0.02, m=1.0, order=2), th.nn.ReLU, "fixed (ReLU)"),
    "fixed (tanh)": (lambda: FixedLR(0.01, 0.01), th.nn.Tanh, "fixed (tanh)"),
    "order 2 (tanh)": (lambda: AdaMa(l=0.02, m=1.0, order=2), th.nn.Tanh, "fixed (tanh)"),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, nargs="+", default=[2, 4, 8, 16])
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--optimizers", nargs="+", default=["sgd", "adam"], choices=["sgd", "adam"])
    parser.add_argument("--steps", type=int, default=20, help="gradient steps per timing")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved timings per variant (median kept)")
    parser.add_argument("--quick", action="store_true", help="2 repeats of 10 steps")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1: stable timings)")
    args = parser.parse_args()
    if args.quick:
        args.steps, args.repeats = 10, 2
    th.set_num_threads(args.threads)
    optimizers = {"sgd": th.optim.SGD, "adam": th.optim.Adam}

    print(f"batch {args.batch_size}, MLP 64x64, {OBS_PER_AGENT} observations and {ACTION_PER_AGENT} actions per agent, "
          f"{args.threads} torch thread(s), median of {args.repeats} x {args.steps} steps\n")
    print("| optimizer | N | variant | ms / step | ratio to fixed | ms / step / agent |")
    print("|---|---|---|---|---|---|")
    for opt_name in args.optimizers:
        for n_agents in args.agents:
            models = {
                name: build(n_agents, make(), activation, optimizers[opt_name], args.batch_size)
                for name, (make, activation, _) in VARIANTS.items()
            }
            for model in models.values():
                model.train(gradient_steps=2, batch_size=args.batch_size)  # warm-up
            times: dict[str, list[float]] = {name: [] for name in models}
            for _ in range(args.repeats):
                for name, model in models.items():
                    start = time.perf_counter()
                    model.train(gradient_steps=args.steps, batch_size=args.batch_size)
                    times[name].append((time.perf_counter() - start) / args.steps * 1e3)
            median = {name: float(np.median(values)) for name, values in times.items()}
            for name, (_, _, baseline) in VARIANTS.items():
                print(f"| {opt_name} | {n_agents} | {name} | {median[name]:.2f} | "
                      f"{median[name] / median[baseline]:.2f} | {median[name] / n_agents:.2f} |")


if __name__ == "__main__":
    main()
