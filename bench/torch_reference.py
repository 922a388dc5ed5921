"""PyTorch reference of the MM-DEGAT networks, the performance anchor of this repository.

What it is: the four networks of the crate (mm-degat, cnn-ppo, degat-ppo, gcn-ppo) at the sizes
of `docs/ARCHITECTURE.md`, with the paper-literal joint actor head and an unbounded mean, i.e. the
Rust `ModelConfig::reference`. The workload is a batch of random states built as in
`src/nn/synthetic.rs`: K = 4 UAVs, N = 100 users, M = 4 stations uniform in a 1000 m square,
UAV-user edges within 350 m and UAV-station edges within 80 m (both directions), a self-loop on
every node, 2 x 64 x 64 uniform images. It needs plain PyTorch only (no torch_geometric: the graph
layers are written with index_add_ and scatter_reduce); PyTorch >= 1.12 (for
scatter_reduce(..., "amax")), CPU build is enough. docs/PERFORMANCE.md's figures used PyTorch 2.15 CPU.

Install:  pip install -r bench/requirements.txt   (torch >= 1.12, the CPU build)
Run:      python bench/torch_reference.py [--model mm-degat] [--batch 64] [--threads 2] [--reps 30]
                                          [--floor | --gemm-only]

It prints the parameter and edge counts and the median milliseconds of a forward pass (no_grad)
and of a train step (forward, a policy-gradient-shaped loss, backward, gradient-norm clipping at
250, one Adam step at lr 1e-4), after 3 warm-up reps, and the share of CPU time the hypervisor
stole during the timed reps (cpu_steal_pct, as `mmdegat bench` reports it; n/a off Linux).
With --floor it then prints the train step's GFLOP of products and convolutions (PyTorch's FLOP
counter), the rate of a 2048^3 GEMM on the same threads, and their quotient: the "GEMM floor", the
least time any implementation could take at this machine's dense rate (docs/PERFORMANCE.md, "Current figures").
It also prints the GEMM's rate on 1 thread: their ratio says whether the threads really had a
core each (about 2x on 2 threads) or shared one with each other or with another guest.
--gemm-only prints the two GEMM rates and nothing else (bench/compare.py's probe of the machine).

`mmdegat bench --model M --batch B --threads T` (src/cli/bench.rs) times the same network on the
same kind of workload in the Rust crate and prints one JSON line; run both with the same M, B and
T on the same machine to compare (docs/PERFORMANCE.md, "Current figures"). The random numbers differ between the
two (torch's generator here, ChaCha8 there); the shapes and distributions are the same.
"""
import argparse, time, statistics
import torch
import torch.nn as nn
import torch.nn.functional as F

K, N, M = 4, 100, 4
NODE_DIM, EDGE_DIM = 8, 3
IMG = 64
D = 256
HID, HEADS = 64, 4


def random_graph(batch, gen):
    """Disjoint union of `batch` graphs, each with UAV-user edges inside 350 m, UAV-station in 80 m, self loops."""
    xs, srcs, dsts, eas = [], [], [], []
    off = 0
    n = K + N + M
    for _ in range(batch):
        pos = torch.rand(n, 2, generator=gen) * 1000.0
        x = torch.zeros(n, NODE_DIM)
        x[:K, 0] = 1; x[K:K + N, 1] = 1; x[K + N:, 2] = 1
        x[:, 3:5] = pos / 1000.0
        x[:, 5:] = torch.rand(n, 3, generator=gen)
        s, d = [], []
        for k in range(K):
            for j in range(K, n):
                dist = (pos[k] - pos[j]).norm()
                lim = 350.0 if j < K + N else 80.0
                if dist <= lim:
                    s += [k, j]; d += [j, k]
        s += list(range(n)); d += list(range(n))
        s = torch.tensor(s); d = torch.tensor(d)
        rel = (pos[d] - pos[s]) / 1000.0
        ea = torch.cat([rel, rel.norm(dim=1, keepdim=True)], 1)
        xs.append(x); srcs.append(s + off); dsts.append(d + off); eas.append(ea)
        off += n
    graph_of_node = torch.arange(batch).repeat_interleave(n)
    return torch.cat(xs), torch.cat(srcs), torch.cat(dsts), torch.cat(eas), graph_of_node


def segment_softmax(score, index, num):
    # score [E, H], softmax over edges sharing the same destination
    mx = torch.full((num, score.shape[1]), -1e30).scatter_reduce(0, index[:, None].expand_as(score), score, "amax")
    e = (score - mx[index]).exp()
    den = torch.zeros(num, score.shape[1]).index_add_(0, index, e)
    return e / den[index]


class DEGATLayer(nn.Module):
    """z_ij = W [h_i || h_j || e_ij]; score = a . LeakyReLU(z_ij) per head; h_i' = ELU(sum_j alpha_ij z_ij)."""
    def __init__(self, din, dout, heads):
        super().__init__()
        self.heads, self.dh = heads, dout // heads
        self.W = nn.Linear(2 * din + EDGE_DIM, dout)
        self.a = nn.Parameter(torch.randn(heads, self.dh) * 0.1)

    def forward(self, h, src, dst, ea):
        z = self.W(torch.cat([h[dst], h[src], ea], 1)).view(-1, self.heads, self.dh)
        score = (F.leaky_relu(z, 0.2) * self.a).sum(-1)
        alpha = segment_softmax(score, dst, h.shape[0])
        out = torch.zeros(h.shape[0], self.heads, self.dh).index_add_(0, dst, alpha[..., None] * z)
        return F.elu(out.reshape(h.shape[0], -1))


class GCNLayer(nn.Module):
    def __init__(self, din, dout):
        super().__init__()
        self.W = nn.Linear(din, dout)

    def forward(self, h, src, dst, ea):
        n = h.shape[0]
        deg = torch.zeros(n).index_add_(0, dst, torch.ones(dst.shape[0]))
        norm = (deg[src] * deg[dst]).rsqrt()
        hw = self.W(h)
        return F.relu(torch.zeros_like(hw).index_add_(0, dst, norm[:, None] * hw[src]))


class AttnPool(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.proj = nn.Linear(d, d); self.w = nn.Linear(d, 1, bias=False)

    def forward(self, h, graph_of_node, batch):
        s = self.w(torch.tanh(self.proj(h)))
        a = segment_softmax(s, graph_of_node, batch)
        return torch.zeros(batch, h.shape[1]).index_add_(0, graph_of_node, a * h)


class CNN(nn.Module):
    def __init__(self):
        super().__init__()
        self.c1 = nn.Conv2d(2, 16, 5, 2, 2); self.c2 = nn.Conv2d(16, 32, 3, 2, 1); self.c3 = nn.Conv2d(32, 32, 3, 2, 1)
        self.fc = nn.Linear(32 * 8 * 8, D)

    def forward(self, img):
        x = F.relu(self.c3(F.relu(self.c2(F.relu(self.c1(img))))))
        return F.relu(self.fc(x.flatten(1))), x.flatten(2).transpose(1, 2)  # [B, D], tokens [B, 64, 32]


class Net(nn.Module):
    def __init__(self, model):
        super().__init__()
        self.model = model
        if model in ("mm-degat", "cnn-ppo"):
            self.cnn = CNN()
        if model in ("mm-degat", "degat-ppo"):
            self.g1 = DEGATLayer(NODE_DIM, HID, HEADS); self.g2 = DEGATLayer(HID, HID, HEADS)
            self.pool = AttnPool(HID); self.gproj = nn.Linear(HID, D)
        if model == "gcn-ppo":
            self.g1 = GCNLayer(NODE_DIM, HID); self.g2 = GCNLayer(HID, HID); self.gproj = nn.Linear(HID, D)
        if model == "mm-degat":
            # queries are the 256-d modality vectors; keys/values are the other modality's raw tokens
            self.g_from_i = nn.MultiheadAttention(D, 4, batch_first=True, kdim=32, vdim=32)
            self.i_from_g = nn.MultiheadAttention(D, 4, batch_first=True, kdim=HID, vdim=HID)
            self.ln_g = nn.LayerNorm(D); self.ln_i = nn.LayerNorm(D); self.gate = nn.Linear(2 * D, 2)
        self.actor = nn.Sequential(nn.Linear(D, 256), nn.Tanh(), nn.Linear(256, 2 * K))
        self.critic = nn.Sequential(nn.Linear(D, 256), nn.Tanh(), nn.Linear(256, 1))
        self.log_std = nn.Parameter(torch.zeros(2 * K))

    def forward(self, img, x, src, dst, ea, gon, B):
        m = self.model
        if m == "cnn-ppo":
            f, _ = self.cnn(img)
        elif m == "gcn-ppo":
            h = self.g2(self.g1(x, src, dst, ea), src, dst, ea)
            f = F.relu(self.gproj(torch.zeros(B, HID).index_add_(0, gon, h) / (K + N + M)))
        else:
            h = self.g2(self.g1(x, src, dst, ea), src, dst, ea)
            fg = F.relu(self.gproj(self.pool(h, gon, B)))
            if m == "degat-ppo":
                f = fg
            else:
                fi, itok = self.cnn(img)
                ntok = h.view(B, K + N + M, HID)
                g_enh, _ = self.g_from_i(fg[:, None], itok, itok)
                i_enh, _ = self.i_from_g(fi[:, None], ntok, ntok)
                gf = self.ln_g(fg + g_enh[:, 0]); imf = self.ln_i(fi + i_enh[:, 0])
                g = torch.softmax(self.gate(torch.cat([gf, imf], 1)), 1)
                f = g[:, :1] * gf + g[:, 1:] * imf
        return self.actor(f), self.critic(f)


def cpu_time():
    """(steal, total) jiffies of the machine-wide `cpu` line of /proc/stat, or None off Linux.

    Mirrors src/cli/cpu_steal.rs: user, nice, system, idle, iowait, irq, softirq and steal."""
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("cpu "):
                    v = [int(t) for t in line.split()[1:9]]
                    return (v[7], sum(v)) if len(v) == 8 else None
    except (OSError, ValueError):
        return None
    return None


def steal_pct(start, end):
    """Share of CPU time stolen by the hypervisor between two cpu_time() samples, in percent."""
    if start is None or end is None or end[1] <= start[1]:
        return "n/a"
    return f"{100.0 * (end[0] - start[0]) / (end[1] - start[1]):.1f}"


def train_step_flops(net, opt, img, x, src, dst, ea, gon, B, act):
    """FLOPs of one train step's products and convolutions (forward and backward), as PyTorch's
    FLOP counter (torch.utils.flop_counter, torch >= 2.1) counts them: 2 per multiply-add.
    Elementwise ops, the graph scatters and Adam are not counted: they are memory-bound, and the
    floor is the time the dense arithmetic alone would take."""
    try:
        from torch.utils.flop_counter import FlopCounterMode
    except ImportError:
        raise SystemExit(f"torch_reference.py: --floor needs torch >= 2.1 (its FLOP counter); this is {torch.__version__}")
    with FlopCounterMode(display=False) as counter:
        mu, v = net(img, x, src, dst, ea, gon, B)
        logp = (-0.5 * ((act - mu) / net.log_std.exp()) ** 2 - net.log_std).sum(1)
        loss = -(logp * torch.randn(B)).mean() + 0.5 * (v.squeeze(1) ** 2).mean()
        opt.zero_grad(); loss.backward()
    opt.zero_grad()
    return counter.get_total_flops()


def gemm_gflops(n=2048, reps=10):
    """Best-of-`reps` rate of PyTorch's own n^3 float32 GEMM on the current threads, in GFLOP/s:
    what this machine's dense arithmetic reaches right now, so the floor moves with the machine."""
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(3):
        a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter(); a @ b; best = min(best, time.perf_counter() - t0)
    return 2 * n ** 3 / best / 1e9


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--model", default="mm-degat")
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--floor", action="store_true",
                    help="also count the train step's FLOPs and time a 2048^3 GEMM, and print the floor")
    ap.add_argument("--gemm-only", action="store_true",
                    help="only time the 2048^3 GEMM on --threads threads and on 1, and print both rates")
    a = ap.parse_args()
    if a.gemm_only:
        torch.set_num_threads(a.threads)
        rate = gemm_gflops()
        torch.set_num_threads(1)
        print(f"gemm gemm_gflops={rate:.1f}  gemm_gflops_1_thread={gemm_gflops():.1f}")
        return
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    B = a.batch
    img = torch.rand(B, 2, IMG, IMG, generator=gen)
    x, src, dst, ea, gon = random_graph(B, gen)
    net = Net(a.model)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    nparams = sum(p.numel() for p in net.parameters())
    act = torch.randn(B, 2 * K, generator=gen)
    fw, step = [], []
    steal_start = None
    for r in range(a.reps + 3):
        if r == 3:
            steal_start = cpu_time()
        t0 = time.perf_counter()
        with torch.no_grad():
            net(img, x, src, dst, ea, gon, B)
        t1 = time.perf_counter()
        mu, v = net(img, x, src, dst, ea, gon, B)
        logp = (-0.5 * ((act - mu) / net.log_std.exp()) ** 2 - net.log_std).sum(1)
        loss = -(logp * torch.randn(B)).mean() + 0.5 * (v.squeeze(1) ** 2).mean()
        opt.zero_grad(); loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 250.0)
        opt.step()
        t2 = time.perf_counter()
        if r >= 3:
            fw.append((t1 - t0) * 1e3); step.append((t2 - t1) * 1e3)
    steal = steal_pct(steal_start, cpu_time())
    print(f"torch {torch.__version__} model={a.model} threads={a.threads} batch={B} params={nparams} edges={src.shape[0]}")
    print(f"forward_ms median={statistics.median(fw):.2f}  train_step_ms median={statistics.median(step):.2f}  cpu_steal_pct={steal}")
    if a.floor:
        gflop = train_step_flops(net, opt, img, x, src, dst, ea, gon, B, act) / 1e9
        rate = gemm_gflops()
        torch.set_num_threads(1)
        rate1 = gemm_gflops()
        torch.set_num_threads(a.threads)
        print(f"floor train_step_gflop={gflop:.3f}  gemm_gflops={rate:.1f}  floor_ms={1e3 * gflop / rate:.2f}  "
              f"gemm_gflops_1_thread={rate1:.1f}")


if __name__ == "__main__":
    main()
