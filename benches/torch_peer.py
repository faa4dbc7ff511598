#!/usr/bin/env python3
"""The learned policy's network in PyTorch, timed interleaved with safecast's own.

Called by `safecast bench learned --peer torch` (which makes the venv `target/torch-venv`).
The network is `src/policy/learned/model.rs` layer for layer, with the same parameter names
(`agent.patch.w`, ..., `aux.b`) and shapes; the shipped `model.safetensors` loads into it
tensor for tensor, and the script fails loudly when the names, the shapes or the count
(869,836 for the shipped shape) differ. It then checks that both give the same actions on one
observation, and times, for 1 and 2 threads, alternating a safecast run
(`safecast bench learned --json`, `RAYON_NUM_THREADS` set) with the same work in PyTorch:

* training samples/s at batch 64 (featurising a batch, forward, L1 loss, backward, AdamW);
* inference at batch 1, end to end from a 256 px observation (resize to the input side,
  patches, prompt and state features, forward), median and p90.

It prints one table with the ratios (safecast / PyTorch: above 1 means safecast is faster for
samples/s, slower for latency). `--quick` is the tiny version CI can run.
"""

import argparse
import json
import math
import os
import statistics
import struct
import subprocess
import sys
import time
import warnings

warnings.filterwarnings("ignore")

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

CAMERAS = ("agent", "wrist")
AUX_DIM = 6
STATE_FEATURES = 11
SHIPPED_PARAMETERS = 869_836
PROMPT = "pick up the black bowl on the stove and place it on the plate"
STATE = [-0.2, 0.0, 1.1, 3.1, 0.0, 0.0, 0.04, -0.04]


def fail(msg):
    print(f"torch_peer: error: {msg}", file=sys.stderr)
    sys.exit(2)


def load_safetensors(path):
    """The tensors of a safetensors file (f32 only), by name; no safetensors package needed."""
    with open(path, "rb") as f:
        data = f.read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    body = memoryview(data)[8 + n :]
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        if info["dtype"] != "F32":
            fail(f"tensor {name} is {info['dtype']}, not F32")
        a, b = info["data_offsets"]
        t = torch.frombuffer(bytearray(body[a:b]), dtype=torch.float32)
        out[name] = t.reshape(info["shape"]).clone()
    return out


class Lin(torch.nn.Module):
    """`x @ w + b` with `w` of shape [in, out], as model.rs stores it."""

    def __init__(self, fan_in, fan_out):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(fan_in, fan_out))
        self.b = torch.nn.Parameter(torch.zeros(fan_out))

    def forward(self, x):
        return torch.addmm(self.b, x, self.w)


class Camera(torch.nn.Module):
    def __init__(self, s):
        super().__init__()
        d, t = s["token_dim"], tokens(s)
        self.patch = Lin(patch_len(s), d)
        self.pos = torch.nn.Parameter(torch.zeros(t, d))
        self.film = Lin(s["lang_dim"], 2 * d)
        self.mlp1 = Lin(d, s["token_mlp_dim"])
        self.mlp2 = Lin(s["token_mlp_dim"], d)
        self.kp = Lin(d, s["keypoints"])

    def forward(self, patches, lang, grid, s):
        t, d, k = tokens(s), s["token_dim"], s["keypoints"]
        b = lang.shape[0]
        x = self.patch(patches).reshape(b, t, d) + self.pos
        film = self.film(lang)
        gamma = (film[:, :d] + 1.0).unsqueeze(1)
        beta = film[:, d:].unsqueeze(1)
        x = F.gelu(x * gamma + beta, approximate="tanh").reshape(b * t, d)
        h = F.gelu(self.mlp1(x), approximate="tanh")
        x = x + self.mlp2(h)
        attn = self.kp(x).reshape(b, t, k).transpose(1, 2)
        attn = torch.softmax(attn, dim=-1)
        kp = (attn.reshape(b * k, t) @ grid).reshape(b, 2 * k)
        mean = x.reshape(b, t, d).mean(1)
        return torch.cat([kp, mean], 1)


class Net(torch.nn.Module):
    """model.rs's `Net`: the same modules, so `named_parameters` gives its names."""

    def __init__(self, s):
        super().__init__()
        self.s = s
        self.agent = Camera(s)
        self.wrist = Camera(s)
        self.lang = Lin(s["prompt_buckets"], s["lang_dim"])
        self.state = Lin(STATE_FEATURES, s["state_dim"])
        fused = 2 * (2 * s["keypoints"] + s["token_dim"]) + s["lang_dim"] + s["state_dim"]
        self.fuse1 = Lin(fused, s["hidden_dim"])
        self.fuse2 = Lin(s["hidden_dim"], s["hidden_dim"])
        self.act = Lin(s["hidden_dim"], s["horizon"] * 7)
        self.aux = Lin(s["hidden_dim"], AUX_DIM)
        n = s["image_px"] // s["patch_px"]
        c = [(2.0 * i + 1.0) / n - 1.0 for i in range(n)]
        self.register_buffer("grid", torch.tensor([[c[x], c[y]] for y in range(n) for x in range(n)]))

    def forward(self, patches_agent, patches_wrist, prompt, state):
        lang = torch.tanh(self.lang(prompt))
        a = self.agent(patches_agent, lang, self.grid, self.s)
        w = self.wrist(patches_wrist, lang, self.grid, self.s)
        st = F.gelu(self.state(state), approximate="tanh")
        h = F.gelu(self.fuse1(torch.cat([a, w, lang, st], 1)), approximate="tanh")
        hidden = F.gelu(self.fuse2(h), approximate="tanh")
        return hidden, self.act(hidden), self.aux(hidden)


def tokens(s):
    n = s["image_px"] // s["patch_px"]
    return n * n


def patch_len(s):
    return s["patch_px"] * s["patch_px"] * 3


def load_net(model_dir):
    card = json.load(open(os.path.join(model_dir, "card.json")))
    s = card["net"]
    net = Net(s)
    tensors = load_safetensors(os.path.join(model_dir, "model.safetensors"))
    ours = dict(net.named_parameters())
    if set(ours) != set(tensors):
        fail(
            f"parameter names differ: only in PyTorch {sorted(set(ours) - set(tensors))}, "
            f"only in the file {sorted(set(tensors) - set(ours))}"
        )
    for name, p in ours.items():
        if tuple(p.shape) != tuple(tensors[name].shape):
            fail(f"{name}: PyTorch {tuple(p.shape)}, file {tuple(tensors[name].shape)}")
        with torch.no_grad():
            p.copy_(tensors[name])
    count = sum(p.numel() for p in net.parameters())
    if s == DEFAULT_SHAPE and count != SHIPPED_PARAMETERS:
        fail(f"{count} parameters; the shipped shape has {SHIPPED_PARAMETERS}")
    return net, card, count


DEFAULT_SHAPE = {
    "image_px": 64,
    "patch_px": 8,
    "token_dim": 128,
    "token_mlp_dim": 256,
    "keypoints": 32,
    "prompt_buckets": 1024,
    "lang_dim": 64,
    "state_dim": 64,
    "hidden_dim": 512,
    "horizon": 10,
}


# --- features (src/policy/learned/features.rs) -------------------------------------------


def fnv1a64(b):
    h = 0xCBF29CE484222325
    for x in b:
        h = ((h ^ x) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def prompt_features(prompt, buckets):
    words, cur = [], []
    for ch in prompt:
        if ch.isalnum():
            cur.append(ch)
        elif cur:
            words.append("".join(cur).lower())
            cur = []
    if cur:
        words.append("".join(cur).lower())
    grams = words + [f"{a} {b}" for a, b in zip(words, words[1:])]
    v = [0.0] * buckets
    for g in grams:
        v[fnv1a64(g.encode()) % buckets] += 1.0
    norm = math.sqrt(sum(x * x for x in v))
    return torch.tensor([x / norm for x in v] if norm > 0 else v, dtype=torch.float32)


def state_features(state, norm):
    """Position, the first two columns of the axis-angle's rotation matrix, fingers; normalised."""
    ax = state[3:6]
    th = math.sqrt(sum(x * x for x in ax))
    if th < 1e-12:
        m = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    else:
        x, y, z = (a / th for a in ax)
        c, s_, C = math.cos(th), math.sin(th), 1 - math.cos(th)
        m = [
            [c + x * x * C, x * y * C - z * s_, x * z * C + y * s_],
            [y * x * C + z * s_, c + y * y * C, y * z * C - x * s_],
            [z * x * C - y * s_, z * y * C + x * s_, c + z * z * C],
        ]
    f = list(state[:3]) + [m[0][0], m[1][0], m[2][0], m[0][1], m[1][1], m[2][1]] + list(state[6:8])
    mean, std = norm["state"]["mean"], norm["state"]["std"]
    return torch.tensor([(v - mu) / sd for v, mu, sd in zip(f, mean, std)], dtype=torch.float32)


def patches(img, p):
    """[B, H, W, 3] u8 → [B·T, p·p·3] in [-0.5, 0.5], patches and pixels row-major."""
    b, h, w, _ = img.shape
    n = h // p
    x = img.to(torch.float32) / 255.0 - 0.5
    x = x.reshape(b, n, p, n, p, 3).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(b * n * n, p * p * 3)


def resize_with_pad(img, side):
    """[H, W, 3] u8 → [side, side, 3] u8: antialiased bilinear, aspect kept, black padding."""
    h, w, _ = img.shape
    if (h, w) == (side, side):
        return img
    ratio = max(w / side, h / side)
    rw, rh = max(1, min(side, int(w / ratio))), max(1, min(side, int(h / ratio)))
    x = img.permute(2, 0, 1).unsqueeze(0).to(torch.float32)
    x = F.interpolate(x, size=(rh, rw), mode="bilinear", antialias=True, align_corners=False)
    x = x.round().clamp(0, 255).to(torch.uint8)[0].permute(1, 2, 0)
    out = torch.zeros(side, side, 3, dtype=torch.uint8)
    py, px = (side - rh) // 2, (side - rw) // 2
    out[py : py + rh, px : px + rw] = x
    return out


def act(net, card, agent, wrist, state, prompt):
    """Model::act: the observation to a clamped [H][7] action chunk."""
    s = card["net"]
    px = s["image_px"]
    a = resize_with_pad(agent, px).unsqueeze(0)
    w = resize_with_pad(wrist, px).unsqueeze(0)
    pr = prompt_features(prompt, s["prompt_buckets"]).unsqueeze(0)
    st = state_features(state, card["norm"]).unsqueeze(0)
    _, actions, _ = net(patches(a, s["patch_px"]), patches(w, s["patch_px"]), pr, st)
    mean = torch.tensor(card["norm"]["action"]["mean"])
    std = torch.tensor(card["norm"]["action"]["std"])
    return (actions.reshape(-1, 7) * std + mean).clamp(-1.0, 1.0)


def check_image(px, mul, add):
    """The deterministic check observation (the same as `safecast bench learned --json`)."""
    i = torch.arange(px * px * 3, dtype=torch.int64)
    return ((i * mul + add) % 256).to(torch.uint8).reshape(px, px, 3)


# --- timing ---------------------------------------------------------------------------------


def torch_training(net, s, batch, steps, gen):
    """Median step time (s) of featurise + forward + L1 (+ 0.5 aux) + backward + AdamW."""
    px, p = s["image_px"], s["patch_px"]
    frames = torch.randint(0, 256, (batch, 2, px, px, 3), dtype=torch.uint8, generator=gen)
    targets = torch.randn(batch, s["horizon"] * 7, generator=gen)
    aux_targets = torch.randn(batch, AUX_DIM, generator=gen)
    prompt = prompt_features(PROMPT, s["prompt_buckets"]).repeat(batch, 1)
    state = torch.randn(batch, STATE_FEATURES, generator=gen)
    decay = [q for n, q in net.named_parameters() if n.endswith(".w")]
    rest = [q for n, q in net.named_parameters() if not n.endswith(".w")]
    opt = torch.optim.AdamW(
        [{"params": decay, "weight_decay": 1e-4}, {"params": rest, "weight_decay": 0.0}],
        lr=1e-4,
        betas=(0.9, 0.999),
        eps=1e-8,
    )
    ar = torch.arange(px)
    times = []
    for i in range(steps + 2):
        t0 = time.perf_counter()
        cams = []
        for cam in range(2):
            sh = torch.randint(-2, 3, (batch, 2), generator=gen)
            rows = (ar[None, :] + sh[:, 1:2]).clamp(0, px - 1)
            cols = (ar[None, :] + sh[:, 0:1]).clamp(0, px - 1)
            img = frames[:, cam]
            img = img[torch.arange(batch)[:, None, None], rows[:, :, None], cols[:, None, :]]
            cams.append(patches(img, p))
        _, actions, aux = net(cams[0], cams[1], prompt, state)
        # The loss of `safecast train` (and of its bench): L1 on the actions, plus 0.5 × L1
        # on the auxiliary head.
        loss = (actions - targets).abs().mean() + 0.5 * (aux - aux_targets).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def torch_inference(net, card, px, n, gen):
    """Sorted latencies (ms) of `act` on `px` px observations."""
    agent = torch.randint(0, 256, (px, px, 3), dtype=torch.uint8, generator=gen)
    wrist = torch.randint(0, 256, (px, px, 3), dtype=torch.uint8, generator=gen)
    out = []
    with torch.inference_mode():
        for _ in range(n + 3):
            t0 = time.perf_counter()
            act(net, card, agent, wrist, STATE, PROMPT)
            out.append((time.perf_counter() - t0) * 1e3)
    return sorted(out[3:])


def pct(xs, q):
    return xs[int((len(xs) - 1) * q)]


def safecast_run(exe, model, threads, args):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    cmd = [
        exe, "-q", "bench", "learned", "--json", "--model", model,
        "--sizes", str(args.obs_px), "--batch", str(args.batch),
        "--steps", str(args.steps), "--inferences", str(args.inferences),
    ]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        fail(f"{' '.join(cmd)} exited {r.returncode}: {r.stderr.strip()}")
    return json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--safecast", required=True, help="the safecast binary")
    ap.add_argument("--model", required=True, help="model directory (card.json, model.safetensors)")
    ap.add_argument("--rounds", type=int, default=3, help="alternations per thread count")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=10, help="optimiser steps timed per round")
    ap.add_argument("--inferences", type=int, default=100, help="inferences timed per round")
    ap.add_argument("--obs-px", type=int, default=256, help="observation side for inference")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--train-model", help="also time training at this model's shape (both "
                    "sides; its weights load into the PyTorch net as --model's do)")
    ap.add_argument("--quick", action="store_true", help="tiny run (CI): 1 round, 2 steps, 5 calls")
    args = ap.parse_args()
    if args.quick:
        args.rounds, args.steps, args.inferences = 1, 2, 5

    net, card, count = load_net(args.model)
    print(f"torch {torch.__version__}: {count:,} parameters, names and shapes match {args.model}")

    # Same observation, same weights: the same actions (the resize is skipped at the input side).
    first = safecast_run(args.safecast, args.model, 1, argparse.Namespace(
        obs_px=args.obs_px, batch=2, steps=1, inferences=1))
    px = card["net"]["image_px"]
    with torch.inference_mode():
        ours = act(net, card, check_image(px, 7, 3), check_image(px, 13, 5), STATE, PROMPT)
    theirs = torch.tensor(first["check_actions"])
    diff = (ours - theirs).abs().max().item()
    if not diff < 1e-4:
        fail(f"PyTorch and safecast actions differ by {diff} on the check observation")
    print(f"check observation: actions agree within {diff:.1e}")

    extra = None
    if args.train_model:
        net2, card2, count2 = load_net(args.train_model)
        s2 = card2["net"]
        print(f"training also at {args.train_model}'s shape ({s2['image_px']}/{s2['patch_px']} px "
              f"inputs/patches): {count2:,} parameters, names and shapes match")
        extra = (net2, card2)

    gen = torch.Generator().manual_seed(0)
    rows = []
    extra_rows = []
    for threads in [int(t) for t in args.threads.split(",")]:
        torch.set_num_threads(threads)
        sc_sps, pt_sps, sc_inf, pt_inf, x_sc, x_pt = [], [], [], [], [], []
        for _ in range(args.rounds):
            r = safecast_run(args.safecast, args.model, threads, args)
            sc_sps.append(r["train_samples_per_sec"])
            sc_inf += r["inference_ms"][str(args.obs_px)]
            pt_sps.append(args.batch / torch_training(net, card["net"], args.batch, args.steps, gen))
            pt_inf += torch_inference(net, card, args.obs_px, args.inferences, gen)
            if extra:
                r2 = safecast_run(args.safecast, args.train_model, threads,
                                  argparse.Namespace(obs_px=args.obs_px, batch=args.batch,
                                                     steps=args.steps, inferences=1))
                x_sc.append(r2["train_samples_per_sec"])
                x_pt.append(args.batch / torch_training(extra[0], extra[1]["net"], args.batch,
                                                        args.steps, gen))
        if extra:
            extra_rows.append((threads, statistics.median(x_sc), statistics.median(x_pt)))
        sc_inf.sort()
        pt_inf.sort()
        rows.append((threads, statistics.median(sc_sps), statistics.median(pt_sps),
                     pct(sc_inf, 0.5), pct(pt_inf, 0.5), pct(sc_inf, 0.9), pt_inf and pct(pt_inf, 0.9)))
        load = os.getloadavg()
        print(f"threads {threads} done (load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f})", flush=True)

    print()
    print(f"| threads | train samples/s safecast | PyTorch | ratio | inference median ms safecast | PyTorch | ratio | p90 ms safecast | PyTorch | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for t, ss, ps, sm, pm, s9, p9 in rows:
        print(f"| {t} | {ss:.0f} | {ps:.0f} | {ss / ps:.2f} | {sm:.2f} | {pm:.2f} | {sm / pm:.2f} | {s9:.2f} | {p9:.2f} | {s9 / p9:.2f} |")
    print(f"\nbatch {args.batch}, {args.rounds} rounds of {args.steps} steps and {args.inferences} "
          f"inferences ({args.obs_px} px observations) per thread count; training ratio > 1: "
          f"safecast faster; latency ratio < 1: safecast faster")
    if extra_rows:
        s2 = extra[1]["net"]
        print(f"\ntraining at {args.train_model}'s shape ({s2['image_px']}/{s2['patch_px']} px), "
              f"interleaved in the same rounds:\n")
        print("| threads | train samples/s safecast | PyTorch | ratio |")
        print("|---|---|---|---|")
        for t, ss, ps in extra_rows:
            print(f"| {t} | {ss:.0f} | {ps:.0f} | {ss / ps:.2f} |")
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
