"""A CleanRL-style single-file PPO on `mmdegat.VectorEnv`, with a plain-PyTorch graph network.

The vector env steps N environments in Rust and returns their graphs joined as PyTorch Geometric
joins a batch (`x`, `edge_index`, `edge_attr`, `batch`), so a GNN reads all N at once. The
network, in plain torch (no torch_geometric needed):

    h0 = MLP(x)                                             every node, (N nodes, F) -> H
    m_ij = MLP([h_j, e_ij]),  h_i += mean_j m_ij  (x2)      messages along edges j -> i
    actor: each UAV's own row h_k -> MLP -> tanh -> mean (2); one learned log-std per dimension
    critic: [mean of the UAV rows, mean of all rows] per graph -> MLP -> value

PPO as in CleanRL's `ppo_continuous_action.py`: GAE, advantage normalisation, clipped ratio and
value loss, gradient-norm clipping, annealed learning rate; every setting is a flag below.
Two departures, both forced by the data: minibatches are whole time steps (every environment of
those steps), because a step's graphs are stored joined; and since every episode lasts T_max
slots and all environments start together, they all truncate on the same step, so the env's
next-step autoreset is run at once and never recorded as a transition.

Evaluation: the trained policy (mean action and sampled) and Random play the same episodes
(seeds 1 000 000 + i, the validation layouts of run seed 0) and the script prints their
episode-end composite F x E.

    pip install ./python torch
    python examples/python/cleanrl_gnn_ppo.py --total-timesteps 200000

Not run in CI (PyTorch is large). Measured figures are in python/README.md, "Examples".
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn as nn

import mmdegat

EVAL_BASE = 1_000_000


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="k4n100")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-timesteps", type=int, default=200_000, help="environment steps (all envs)")
    p.add_argument("--num-envs", type=int, default=16)
    p.add_argument("--env-threads", type=int, default=1, help="threads of the vector env's pool")
    p.add_argument("--torch-threads", type=int, default=1)
    p.add_argument("--num-steps", type=int, default=125, help="steps per env per rollout")
    p.add_argument("--learning-rate", type=float, default=3e-4)
    p.add_argument("--anneal-lr", type=int, default=1)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--num-minibatches", type=int, default=5, help="minibatches of whole time steps")
    p.add_argument("--update-epochs", type=int, default=4)
    p.add_argument("--clip-coef", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.0)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--max-grad-norm", type=float, default=0.5)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--eval-episodes", type=int, default=10)
    return p.parse_args()


def mlp(d_in: int, d_out: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(d_in, hidden), nn.Tanh(), nn.Linear(hidden, d_out))


class Graphs:
    """One or more joined graph batches as tensors: node features, edges, and which graph each
    node belongs to. `join` offsets the node ids of each part, as PyG's `Batch` does."""

    def __init__(self, x, edge_index, edge_attr, graphs: int):
        self.x, self.edge_index, self.edge_attr, self.graphs = x, edge_index, edge_attr, graphs

    @staticmethod
    def from_obs(graph: dict, graphs: int) -> "Graphs":
        return Graphs(
            torch.as_tensor(graph["x"]),
            torch.as_tensor(graph["edge_index"]),
            torch.as_tensor(graph["edge_attr"]),
            graphs,
        )

    @staticmethod
    def join(parts: list["Graphs"]) -> "Graphs":
        offsets = np.cumsum([0] + [p.x.shape[0] for p in parts[:-1]])
        return Graphs(
            torch.cat([p.x for p in parts]),
            torch.cat([p.edge_index + int(o) for p, o in zip(parts, offsets)], dim=1),
            torch.cat([p.edge_attr for p in parts]),
            sum(p.graphs for p in parts),
        )


class Agent(nn.Module):
    def __init__(self, node_dim: int, nodes: int, num_uavs: int, hidden: int):
        super().__init__()
        self.nodes, self.k = nodes, num_uavs
        self.embed = mlp(node_dim, hidden, hidden)
        self.messages = nn.ModuleList([mlp(hidden + 3, hidden, hidden) for _ in range(2)])
        self.actor = mlp(hidden, 2, hidden)
        self.critic = mlp(2 * hidden, 1, hidden)
        self.log_std = nn.Parameter(torch.zeros(2 * num_uavs))

    def encode(self, g: Graphs) -> torch.Tensor:
        h = torch.tanh(self.embed(g.x))
        src, dst = g.edge_index[0], g.edge_index[1]
        degree = torch.zeros(h.shape[0]).index_add_(0, dst, torch.ones(dst.shape[0])).clamp(min=1.0)
        for layer in self.messages:
            m = layer(torch.cat([h[src], g.edge_attr], dim=1))
            h = h + torch.tanh(torch.zeros_like(h).index_add_(0, dst, m) / degree[:, None])
        return h.view(g.graphs, self.nodes, -1)

    def heads(self, g: Graphs):
        h = self.encode(g)
        uavs = h[:, : self.k]
        mean = torch.tanh(self.actor(uavs)).reshape(g.graphs, 2 * self.k)
        value = self.critic(torch.cat([uavs.mean(1), h.mean(1)], dim=1)).squeeze(1)
        return mean, value

    def act(self, g: Graphs, action=None, deterministic=False):
        mean, value = self.heads(g)
        dist = torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))
        if action is None:
            action = mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), value


def evaluate(agent: Agent, scenario: str, episodes: int, policy: str, rng: np.random.Generator) -> np.ndarray:
    """Episode-end composite of each evaluation episode, with `policy` in {mean, sampled, random}."""
    env = mmdegat.VectorEnv(episodes, scenario, num_threads=1)
    obs, _ = env.reset(seed=EVAL_BASE)
    for _ in range(env.config["episode_slots"]):
        if policy == "random":
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        else:
            with torch.no_grad():
                a, _, _, _ = agent.act(Graphs.from_obs(obs["graph"], episodes), deterministic=policy == "mean")
            action = a.numpy().reshape(env.action_space.shape).astype(np.float32)
        obs, _, _, truncated, info = env.step(action)
    assert truncated.all()
    return info["composite"]


def main() -> None:
    args = parse_args()
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.torch_threads)
    envs = mmdegat.VectorEnv(args.num_envs, args.scenario, num_threads=args.env_threads)
    n, t_steps, k = args.num_envs, args.num_steps, envs.num_uavs
    nodes = envs.observation_space["graph"].nodes
    node_dim = envs.single_observation_space["graph"].node_space.shape[0]
    agent = Agent(node_dim, nodes, k, args.hidden)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=1e-5)

    batch_size = n * t_steps
    num_updates = args.total_timesteps // batch_size
    obs, _ = envs.reset(seed=args.seed)
    start = time.perf_counter()
    for update in range(1, num_updates + 1):
        if args.anneal_lr:
            optimizer.param_groups[0]["lr"] = (1.0 - (update - 1.0) / num_updates) * args.learning_rate
        graphs, actions, logprobs, rewards, dones, values = [], [], [], [], [], []
        episode_ends = []
        for _ in range(t_steps):
            g = Graphs.from_obs(obs["graph"], n)
            with torch.no_grad():
                action, logprob, _, value = agent.act(g)
            obs, reward, _, truncated, info = envs.step(action.numpy().reshape(envs.action_space.shape))
            assert truncated.all() or not truncated.any(), "episodes are expected to end together"
            graphs.append(g)
            actions.append(action)
            logprobs.append(logprob)
            values.append(value)
            rewards.append(torch.as_tensor(reward, dtype=torch.float32))
            dones.append(torch.as_tensor(truncated, dtype=torch.float32))
            if truncated.all():
                episode_ends.append(float(np.mean(info["composite"])))
                # Next-step autoreset: this call resets every env (its action is ignored).
                obs, _, _, _, _ = envs.step(np.zeros(envs.action_space.shape, dtype=np.float32))
        with torch.no_grad():
            _, _, _, next_value = agent.act(Graphs.from_obs(obs["graph"], n))
        # GAE; a truncated step does not bootstrap (as CleanRL treats a time limit).
        advantages = torch.zeros(t_steps, n)
        last = torch.zeros(n)
        for t in reversed(range(t_steps)):
            not_done = 1.0 - dones[t]
            nxt = next_value if t == t_steps - 1 else values[t + 1]
            delta = rewards[t] + args.gamma * nxt * not_done - values[t]
            last = delta + args.gamma * args.gae_lambda * not_done * last
            advantages[t] = last
        returns = advantages + torch.stack(values)
        b_actions, b_logprobs = torch.stack(actions), torch.stack(logprobs)

        steps_per_mb = t_steps // args.num_minibatches
        clipfracs = []
        for _ in range(args.update_epochs):
            order = np.random.permutation(t_steps)
            for s in range(0, t_steps, steps_per_mb):
                idx = order[s : s + steps_per_mb]
                g = Graphs.join([graphs[i] for i in idx])
                _, newlogprob, entropy, newvalue = agent.act(g, b_actions[idx].reshape(-1, 2 * k))
                logratio = newlogprob - b_logprobs[idx].reshape(-1)
                ratio = logratio.exp()
                with torch.no_grad():
                    clipfracs.append(((ratio - 1.0).abs() > args.clip_coef).float().mean().item())
                adv = advantages[idx].reshape(-1)
                adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip_coef, 1 + args.clip_coef)).mean()
                ret, old_v = returns[idx].reshape(-1), torch.stack(values)[idx].reshape(-1)
                v_clipped = old_v + (newvalue - old_v).clamp(-args.clip_coef, args.clip_coef)
                v_loss = 0.5 * torch.max((newvalue - ret) ** 2, (v_clipped - ret) ** 2).mean()
                loss = pg_loss - args.ent_coef * entropy.mean() + args.vf_coef * v_loss
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                optimizer.step()
        if episode_ends or update == num_updates:
            elapsed = time.perf_counter() - start
            last_ends = f"episode-end composite {episode_ends[-1]:.3f}" if episode_ends else ""
            print(
                f"update {update}/{num_updates}  steps {update * batch_size}  {update * batch_size / elapsed:.0f} steps/s  "
                f"pg {pg_loss.item():.3f}  v {v_loss.item():.3f}  clipfrac {np.mean(clipfracs):.3f}  {last_ends}",
                flush=True,
            )
    train_s = time.perf_counter() - start

    rng = np.random.default_rng(args.seed)
    print(f"{args.scenario}: {num_updates * batch_size} steps in {train_s:.0f} s")
    print(f"composite over {args.eval_episodes} episodes (seeds {EVAL_BASE}..{EVAL_BASE + args.eval_episodes - 1}):")
    for policy in ("mean", "sampled", "random"):
        scores = evaluate(agent, args.scenario, args.eval_episodes, policy, rng)
        print(f"  {policy:8s} {scores.mean():.3f} +- {scores.std():.3f}")


if __name__ == "__main__":
    main()
