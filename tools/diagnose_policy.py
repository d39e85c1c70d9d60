"""Why does a trained policy fail under greedy evaluation? Measure it.

    python tools/diagnose_policy.py --data runs/quick/data --checkpoint RUN/checkpoints/X.pt

Prints, for one checkpoint on one split:

1. **Activation scales** on a batch of real observations: the std of the fused state fed to the
   LSTM and the fraction of LSTM gate pre-activations beyond +-3 (saturated sigmoid / tanh:
   almost no gradient flows through such gates).
2. **Greedy vs sampled** evaluation on the first N episodes of the fixed list: SR, the action
   histogram and, with the shortest-path expert watching, the mean probability of Done at goal
   states (the expert would call Done) and elsewhere, and how often Done is the argmax at a goal.
   A policy whose P(Done) is the same at goals and elsewhere has not learned when to stop; under
   argmax it then never stops.

Used for docs/paper-mapping.md item 29 (the state LayerNorm). Not part of the package: a
developer's tool, kept so the numbers quoted in the docs can be re-measured.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np
import torch

from cogrnav.envs.core import EnvConfig
from cogrnav.envs.episodes import load_episode_list
from cogrnav.envs.objectnav import as_dataset
from cogrnav.envs.vector import BatchedObjectNav
from cogrnav.evaluate.agents import OracleAgent
from cogrnav.evaluate.runner import evaluate
from cogrnav.evaluate.select import episode_subset
from cogrnav.models.agent import Agent
from cogrnav.train.policy import load_agent, load_policy, obs_to_torch

DONE = 5


@torch.no_grad()
def activation_scales(agent: Agent, data: Path, batch: int = 64, seed: int = 0) -> dict[str, float]:
    """State std and LSTM gate saturation on ``batch`` observations after a few random steps."""
    env = BatchedObjectNav(as_dataset(data), batch, EnvConfig())
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    for _ in range(5):
        obs, *_ = env.step(rng.integers(0, DONE, batch))
    env.close()
    t = obs_to_torch(obs, torch.device("cpu"))
    raw = agent.state(t)  # (B, state_dim), before the optional LayerNorm
    state = agent.state_norm(raw)
    parts = [state, agent.action_embed(t["prev_action"])]
    if agent.target_embed is not None:
        parts.append(agent.target_embed(t["target"]))
    if agent.cfg.target_detection:
        parts.append(agent.target_detection(t))
    x = torch.cat(parts, dim=-1)
    pre = x @ agent.lstm.weight_ih.T + agent.lstm.bias_ih + agent.lstm.bias_hh  # h = 0
    return {
        "fused_state_std": float(raw.std()),
        "lstm_input_state_std": float(state.std()),
        "lstm_preact_std": float(pre.std()),
        "lstm_saturated_fraction": float((pre.abs() > 3).float().mean()),
    }


def run_mode(
    checkpoint: Path, data: Path, split: str, episodes: list, mode: str, seed: int = 0
) -> dict[str, object]:
    """Evaluate with ``greedy`` (argmax) or ``sampled`` actions while the expert labels states."""
    policy = load_policy(checkpoint)
    expert = OracleAgent()
    hist: collections.Counter[int] = collections.Counter()
    at_goal: list[float] = []
    elsewhere: list[float] = []
    argmax_done_at_goal: list[bool] = []

    def act(obs: dict, done: np.ndarray) -> np.ndarray:
        labels = expert.act(obs, done)
        logits = policy.logits(obs, done)
        p_done = logits.softmax(-1)[:, DONE].numpy()
        if mode == "greedy":
            a = logits.argmax(-1)
        else:
            a = torch.distributions.Categorical(logits=logits).sample()
        goal = labels == DONE
        at_goal.extend(p_done[goal].tolist())
        elsewhere.extend(p_done[~goal].tolist())
        argmax_done_at_goal.extend((logits.argmax(-1).numpy() == DONE)[goal].tolist())
        actions = a.numpy().astype(np.int64)
        hist.update(actions.tolist())
        return actions

    policy_bind = policy.bind

    def bind(env: object) -> None:  # both read the env: the expert its tables, the policy its store
        expert.bind(env)
        policy_bind(env)

    policy.act = act  # type: ignore[method-assign]
    policy.bind = bind  # type: ignore[method-assign]
    torch.manual_seed(seed)
    recs = evaluate(data, split, policy, episodes=episodes, progress=False)
    steps = sum(hist.values())
    return {
        "SR %": round(100 * float(np.mean([r["success"] for r in recs])), 1),
        "actions": {a: round(n / steps, 3) for a, n in sorted(hist.items())},
        "P(Done) at goal": round(float(np.mean(at_goal)), 3) if at_goal else None,
        "P(Done) elsewhere": round(float(np.mean(elsewhere)), 3) if elsewhere else None,
        "argmax=Done at goal": (
            round(float(np.mean(argmax_done_at_goal)), 3) if argmax_done_at_goal else None
        ),
        "steps": steps,
    }


def greedy_vs_sampled(
    checkpoint: Path, data: Path, split: str, episodes: int, seed: int = 0
) -> dict[str, dict[str, object]]:
    eps = episode_subset(load_episode_list(data, split), episodes)  # balanced over room types
    return {m: run_mode(checkpoint, data, split, eps, m, seed) for m in ("greedy", "sampled")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--checkpoint", type=Path, required=True)
    ap.add_argument("--split", default="val")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    agent, _ = load_agent(args.checkpoint, "cpu")
    print("activations:", activation_scales(agent, args.data))
    for mode, res in greedy_vs_sampled(
        args.checkpoint, args.data, args.split, args.episodes
    ).items():
        print(f"{mode}:", res)


if __name__ == "__main__":
    main()
