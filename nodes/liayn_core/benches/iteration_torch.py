"""The PyTorch twin of benches/iteration.rs, for a same-machine comparison.

One SAM iteration at batch 256 with Hopper's sizes (11 state dims, 3 action dims): one
discriminator step (expert + replay batches, WGAN-GP with create_graph=True, spectral norm on
every layer, entropy bonus), one critic step (n-step TD3 target with clipped double Q and
target smoothing, Huber), and every 2nd iteration the actor step (clip 40) with Polyak targets.
Also the sampling-time reward of 2560 rows. Same networks as liayn_core: actor 300-200 and twin
critics 400-300 (ReLU, LayerNorm), D 100-100 LeakyReLU(0.1).

    python nodes/liayn_core/benches/iteration_torch.py [--threads N] [--iters N]

Prints the mean wall and process-CPU time per part, like the Rust bench.
"""

import argparse
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

B, OBS, ACT = 256, 11, 3


def mlp(sizes, act, layer_norm):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes):
            if layer_norm:
                layers.append(nn.LayerNorm(sizes[i + 1]))
            layers.append(act())
    for m in layers:
        if isinstance(m, nn.Linear):
            nn.init.orthogonal_(m.weight)
            nn.init.zeros_(m.bias)
    return nn.Sequential(*layers)


class Twin(nn.Module):
    def __init__(self):
        super().__init__()
        self.q1 = mlp([OBS + ACT, 400, 300, 1], nn.ReLU, True)
        self.q2 = mlp([OBS + ACT, 400, 300, 1], nn.ReLU, True)

    def forward(self, s, a):
        x = torch.cat([s, a], 1)
        return self.q1(x).squeeze(1), self.q2(x).squeeze(1)


def discriminator():
    sn = nn.utils.spectral_norm
    return nn.Sequential(
        sn(nn.Linear(OBS + ACT, 100)), nn.LeakyReLU(0.1),
        sn(nn.Linear(100, 100)), nn.LeakyReLU(0.1),
        sn(nn.Linear(100, 1)),
    )


def polyak(target, online, tau=0.005):
    with torch.no_grad():
        for t, o in zip(target.parameters(), online.parameters()):
            t.mul_(1 - tau).add_(o, alpha=tau)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--iters", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    actor = nn.Sequential(mlp([OBS, 300, 200, ACT], nn.ReLU, True), nn.Tanh())
    actor_t = nn.Sequential(mlp([OBS, 300, 200, ACT], nn.ReLU, True), nn.Tanh())
    actor_t.load_state_dict(actor.state_dict())
    critic, critic_t = Twin(), Twin()
    critic_t.load_state_dict(critic.state_dict())
    d = discriminator()
    opt_a = torch.optim.Adam(actor.parameters(), lr=2.5e-4)
    opt_c = torch.optim.Adam(critic.parameters(), lr=2.5e-4)
    opt_d = torch.optim.Adam(d.parameters(), lr=5e-4)

    expert = torch.randn(B, OBS + ACT)
    agent = torch.randn(B, OBS + ACT)
    s, a = torch.randn(B, OBS), torch.randn(B, ACT).clamp(-1, 1)
    ret, s_n = torch.randn(B), torch.randn(B, OBS)
    disc = torch.full((B,), 0.99 ** 10)
    window = torch.randn(B * 10, OBS + ACT)

    def d_step():
        fe, fa = d(expert).squeeze(1), d(agent).squeeze(1)
        loss = F.binary_cross_entropy_with_logits(fe, torch.ones_like(fe)) + \
            F.binary_cross_entropy_with_logits(fa, torch.zeros_like(fa))
        logits = torch.cat([fe, fa])
        p = torch.sigmoid(logits)
        ent = (p * F.softplus(-logits) + (1 - p) * F.softplus(logits)).mean()
        loss = loss - 0.001 * ent
        u = torch.rand(B, 1)
        x = (u * agent + (1 - u) * expert).requires_grad_(True)
        out = torch.sigmoid(d(x))
        g = torch.autograd.grad(out, x, torch.ones_like(out), create_graph=True)[0]
        gp = ((g.norm(2, dim=1) - 1.0) ** 2).mean()
        opt_d.zero_grad()
        (loss + 10.0 * gp).backward()
        opt_d.step()

    def agent_step(i):
        with torch.no_grad():
            noise = (torch.randn(B, ACT) * 0.2).clamp(-0.5, 0.5)
            a_n = (actor_t(s_n) + noise).clamp(-1, 1)
            q1t, q2t = critic_t(s_n, a_n)
            y = ret + disc * torch.min(q1t, q2t)
        q1, q2 = critic(s, a)
        loss = F.smooth_l1_loss(q1, y) + F.smooth_l1_loss(q2, y)
        opt_c.zero_grad()
        loss.backward()
        opt_c.step()
        if i % 2 == 1:
            loss_a = -critic(s, actor(s))[0].mean()
            opt_a.zero_grad()
            loss_a.backward()
            nn.utils.clip_grad_norm_(actor.parameters(), 40.0)
            opt_a.step()
            polyak(actor_t, actor)
            polyak(critic_t, critic)

    def reward():
        with torch.no_grad():
            dd = torch.sigmoid(d(window))
            return -torch.log(1 - dd + 1e-8)

    times = {"D step (WGAN-GP)": [], "agent step (critic + actor/2)": [], "reward of 2560 rows": []}
    for i in range(args.iters + 30):
        parts = []
        for name, f in (("D step (WGAN-GP)", d_step), ("agent step (critic + actor/2)", lambda: agent_step(i)),
                        ("reward of 2560 rows", reward)):
            w0, c0 = time.perf_counter(), time.process_time()
            f()
            parts.append((name, time.perf_counter() - w0, time.process_time() - c0))
        if i >= 30:
            for name, w, c in parts:
                times[name].append((w, c))
    print(f"pytorch {torch.__version__} iteration bench: batch {B}, obs {OBS}, act {ACT}, "
          f"{args.iters} iterations, threads {args.threads}")
    it = [(a[0] + b[0], a[1] + b[1]) for a, b in zip(times["D step (WGAN-GP)"], times["agent step (critic + actor/2)"])]
    for name, v in list(times.items()) + [("iteration (D + agent)", it)]:
        wall = 1e3 * sum(x[0] for x in v) / len(v)
        cpu = 1e3 * sum(x[1] for x in v) / len(v)
        print(f"{name:32} cpu mean {cpu:7.3f} ms   wall mean {wall:7.3f} ms")

    # Batch-1 actor inference, the acting path of a rollout worker.
    s1 = torch.randn(1, OBS)
    walls, cpus = [], []
    with torch.no_grad():
        for i in range(3000):
            w0, c0 = time.perf_counter(), time.process_time()
            actor(s1)
            if i >= 500:
                walls.append(time.perf_counter() - w0)
                cpus.append(time.process_time() - c0)
    print(f"{'actor inference (batch 1)':32} cpu mean {1e6 * sum(cpus) / len(cpus):7.2f} us   "
          f"wall mean {1e6 * sum(walls) / len(walls):7.2f} us")


if __name__ == "__main__":
    main()
