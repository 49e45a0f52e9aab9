"""PyTorch twin of our stage-1 network `SegConfig::cpu_small(20)`, for timing.

It rebuilds the Rust model of crates/psg4d-model (dual ResNet-18 at width
0.25 with an SA-Gate after each stage, the FPN pixel decoder, a 3-layer
Mask2Former decoder with 24 queries) with PyTorch's default init, then
times on the CPU one training step at batch 4 (forward, loss with Hungarian
matching, backward, AdamW with clipping) and batch-1 inference, so the two
implementations can be compared on the same machine and thread count.

Run by hand, never by CI (it needs torch and scipy, which the project does
not depend on):

    /tmp/torchvenv/bin/python tools/bench/torch_cpu_small.py [--threads 2] [--reps 5]

The Rust sources are the specification; each class below names the file it
mirrors. Parameter names follow our safetensors state dict, and
`--check-names models/hoi_rgbd_160/model.safetensors` compares every name
and shape against a saved Rust checkpoint.
"""

import argparse
import json
import math
import statistics
import struct
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment

# SegConfig::cpu_small(20) (crates/psg4d-model/src/config.rs).
NUM_CLASSES = 20
WIDTH = 0.25
BLOCKS = [2, 2, 2, 2]  # ResNet-18, basic blocks
HIDDEN = 64
QUERIES = 24
DECODER_LAYERS = 3
HEADS = 4
FFN = 128

# What the Rust VarMap holds for cpu_small(20): trainable tensors plus the
# batch-norm running means and variances (1 773 061 + 4 800). The module
# below reproduces this count exactly.
RUST_VARMAP_COUNT = 1_777_861

# LossWeights::default() and TrainConfig::default().
W_CLASS, W_BCE, W_DICE, NO_OBJECT, POINTS = 2.0, 5.0, 5.0, 0.1, 256
LR, WEIGHT_DECAY, CLIP = 1e-3, 0.05, 1.0


def scaled(c):
    """Channels times the width multiplier, rounded half away from zero, at least 8."""
    return max(int(math.floor(c * WIDTH + 0.5)), 8)


STAGE_CHANNELS = [scaled(c) for c in (64, 128, 256, 512)]  # 16, 32, 64, 128
STEM_CHANNELS = scaled(64)


class Mlp(nn.Module):
    """nn.rs `Mlp`: linear layers `layers.{i}` with ReLUs between them."""

    def __init__(self, dims):
        super().__init__()
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:]))

    def forward(self, x):
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < last:
                x = F.relu(x)
        return x


# ---------------------------------------------------------------- backbone


class BasicBlock(nn.Module):
    """backbone/resnet.rs `Block` without bottleneck."""

    def __init__(self, cin, planes, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or cin != planes:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, planes, 1, stride, 0, bias=False), nn.BatchNorm2d(planes)
            )

    def forward(self, x):
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        skip = x if self.downsample is None else self.downsample(x)
        return F.relu(y + skip)


def stem_pool(x, shifted):
    """The 3x3 / stride 2 / padding 1 max pool after the stem.

    By default PyTorch's own pool. With `shifted`, the same values computed
    the way resnet.rs `max_pool_3x3_s2` does (candle's pool has no backward):
    edge-replicated padding, the maximum of nine shifted full-size views,
    then every other row and column.
    """
    if not shifted:
        return F.max_pool2d(x, 3, 2, 1)
    h, w = x.shape[-2:]
    p = F.pad(x, (1, 1, 1, 1), mode="replicate")
    m = None
    for dy in range(3):
        for dx in range(3):
            v = p[:, :, dy : dy + h, dx : dx + w]
            m = v if m is None else torch.maximum(m, v)
    return m[:, :, ::2, ::2]


class ResNet(nn.Module):
    """backbone/resnet.rs `ResNet`: stem (7x7/2 conv, BN, ReLU, pool) and four stages."""

    def __init__(self, in_channels, shifted_pool):
        super().__init__()
        self.shifted_pool = shifted_pool
        self.conv1 = nn.Conv2d(in_channels, STEM_CHANNELS, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(STEM_CHANNELS)
        cin = STEM_CHANNELS
        for s, n in enumerate(BLOCKS):
            blocks = []
            for b in range(n):
                stride = 2 if (b == 0 and s > 0) else 1
                blocks.append(BasicBlock(cin, STAGE_CHANNELS[s], stride))
                cin = STAGE_CHANNELS[s]
            setattr(self, f"layer{s + 1}", nn.Sequential(*blocks))

    def stem(self, x):
        return stem_pool(F.relu(self.bn1(self.conv1(x))), self.shifted_pool)

    def stage(self, s, x):
        return getattr(self, f"layer{s + 1}")(x)


class SaGate(nn.Module):
    """sa_gate.rs: channel recalibration by the other modality, then a per-pixel soft gate."""

    def __init__(self, c):
        super().__init__()
        hidden = max(c // 4, 4)
        self.fsp_rgb = Mlp([2 * c, hidden, c])
        self.fsp_depth = Mlp([2 * c, hidden, c])
        self.gate = nn.Conv2d(2 * c, 2, 1)

    def forward(self, r, d):
        ctx = torch.cat([r.mean(dim=(2, 3)), d.mean(dim=(2, 3))], dim=1)  # B x 2C
        a_r = torch.sigmoid(self.fsp_rgb(ctx))[:, :, None, None]
        a_d = torch.sigmoid(self.fsp_depth(ctx))[:, :, None, None]
        r2 = r + d * a_d
        d2 = d + r * a_r
        g = torch.softmax(self.gate(torch.cat([r2, d2], dim=1)), dim=1)
        fused = r2 * g[:, 0:1] + d2 * g[:, 1:2]
        return (r + fused) * 0.5, (d + fused) * 0.5, fused


# ----------------------------------------------------------- pixel decoder


class FpnDecoder(nn.Module):
    """mask2former/pixel_decoder.rs `FpnDecoder`."""

    def __init__(self, channels, dim):
        super().__init__()
        self.lateral = nn.ModuleList(nn.Conv2d(c, dim, 1) for c in channels)
        self.output = nn.ModuleList(nn.Conv2d(dim, dim, 3, padding=1) for _ in range(4))
        self.mask_features = nn.Conv2d(dim, dim, 1)

    def forward(self, feats):
        """feats at 1/4, 1/8, 1/16, 1/32 -> ([1/32, 1/16, 1/8], mask features at 1/4)."""
        outs = [None] * 4
        top = self.lateral[3](feats[3])
        outs[3] = F.relu(self.output[3](top))
        for i in (2, 1, 0):
            lat = self.lateral[i](feats[i])
            h, w = lat.shape[-2:]
            up = F.interpolate(top, size=(2 * top.shape[2], 2 * top.shape[3]), mode="nearest")
            top = lat + up[:, :, :h, :w]  # odd sizes: crop the doubled map
            outs[i] = F.relu(self.output[i](top))
        return [outs[3], outs[2], outs[1]], self.mask_features(outs[0])


# ----------------------------------------------------- transformer decoder


def sine_position(h, w, dim, device):
    """nn.rs `sine_position`: (H*W) x dim, y encodings in the first half, x in the second."""
    half = dim // 2
    i = torch.arange(half, device=device)
    t = torch.pow(10000.0, (2 * (i // 2)).float() / half)
    ey = (torch.arange(h, device=device, dtype=torch.float32) + 1) / h * (2 * math.pi)
    ex = (torch.arange(w, device=device, dtype=torch.float32) + 1) / w * (2 * math.pi)
    even = (i % 2 == 0)[None, :]
    vy, vx = ey[:, None] / t, ex[:, None] / t
    py = torch.where(even, vy.sin(), vy.cos())  # h x half
    px = torch.where(even, vx.sin(), vx.cos())  # w x half
    pos = torch.cat(
        [py[:, None, :].expand(h, w, half), px[None, :, :].expand(h, w, half)], dim=-1
    )
    return pos.reshape(h * w, dim)


class Attention(nn.Module):
    """nn.rs `Attention`: separate q/k/v/out projections, optional additive mask."""

    def __init__(self, dim, heads):
        super().__init__()
        self.heads = heads
        self.q_proj = nn.Linear(dim, dim)
        self.k_proj = nn.Linear(dim, dim)
        self.v_proj = nn.Linear(dim, dim)
        self.out_proj = nn.Linear(dim, dim)

    def forward(self, q, k, v, mask=None):
        b, nq, d = q.shape
        nk = k.shape[1]
        h, dh = self.heads, d // self.heads
        q = self.q_proj(q).reshape(b, nq, h, dh).transpose(1, 2)
        k = self.k_proj(k).reshape(b, nk, h, dh).transpose(1, 2)
        v = self.v_proj(v).reshape(b, nk, h, dh).transpose(1, 2)
        att = torch.matmul(q, k.transpose(2, 3)) / math.sqrt(dh)
        if mask is not None:
            att = att + mask
        y = torch.matmul(att.softmax(dim=-1), v).transpose(1, 2).reshape(b, nq, d)
        return self.out_proj(y)


class DecoderLayer(nn.Module):
    """transformer_decoder.rs `Layer`: masked cross-attention, self-attention, FFN, post-norm."""

    def __init__(self, dim, heads, ffn):
        super().__init__()
        self.cross_attn = Attention(dim, heads)
        self.self_attn = Attention(dim, heads)
        self.ffn = Mlp([dim, ffn, dim])
        self.norm1 = nn.LayerNorm(dim)
        self.norm2 = nn.LayerNorm(dim)
        self.norm3 = nn.LayerNorm(dim)

    def forward(self, q, qpos, src, pos, mask):
        q = self.norm1(q + self.cross_attn(q + qpos, src + pos, src, mask))
        qp = q + qpos
        q = self.norm2(q + self.self_attn(qp, qp, q))
        return self.norm3(q + self.ffn(q))


def attention_mask(masks, h, w):
    """transformer_decoder.rs `attention_mask`: -1e4 where the previous mask logit is below 0
    (probability below 0.5) after resizing to h x w; a query masked everywhere sees everything."""
    m = masks.detach()
    b, q, mh, mw = m.shape
    if mh % h == 0 and mw % w == 0:
        small = F.avg_pool2d(m, (mh // h, mw // w))
    else:
        small = F.interpolate(m, size=(h, w), mode="nearest")
    keep = (small >= 0).float().reshape(b, q, h * w)
    anyk = (keep.sum(dim=2, keepdim=True) > 0).float()
    keep = keep * anyk + (1.0 - anyk)
    return ((keep - 1.0) * 1e4).unsqueeze(1)  # B x 1 x Q x S


class TransformerDecoder(nn.Module):
    """mask2former/transformer_decoder.rs `TransformerDecoder`."""

    def __init__(self, dim, heads, ffn, layers, queries, classes):
        super().__init__()
        self.query_feat = nn.Embedding(queries, dim)
        self.query_embed = nn.Embedding(queries, dim)
        self.level_embed = nn.Embedding(3, dim)
        self.layers = nn.ModuleList(DecoderLayer(dim, heads, ffn) for _ in range(layers))
        self.decoder_norm = nn.LayerNorm(dim)
        self.class_embed = nn.Linear(dim, classes + 1)
        self.mask_embed = Mlp([dim, dim, dim, dim])

    def predict(self, q, mask_feat):
        o = self.decoder_norm(q)
        b, c, h, w = mask_feat.shape
        emb = self.mask_embed(o)
        masks = torch.bmm(emb, mask_feat.reshape(b, c, h * w)).reshape(b, emb.shape[1], h, w)
        return self.class_embed(o), masks

    def forward(self, scales, mask_feat):
        b = mask_feat.shape[0]
        q = self.query_feat.weight.unsqueeze(0).expand(b, -1, -1)
        qpos = self.query_embed.weight.unsqueeze(0).expand(b, -1, -1)
        srcs = []
        for lvl, s in enumerate(scales):
            _, d, h, w = s.shape
            flat = s.reshape(b, d, h * w).transpose(1, 2) + self.level_embed.weight[lvl]
            pos = sine_position(h, w, d, s.device).unsqueeze(0)
            srcs.append((flat, pos, h, w))
        preds = [self.predict(q, mask_feat)]
        for i, layer in enumerate(self.layers):
            src, pos, h, w = srcs[i % len(srcs)]
            am = attention_mask(preds[-1][1], h, w)
            q = layer(q, qpos, src, pos, am)
            preds.append(self.predict(q, mask_feat))
        return preds, self.decoder_norm(q)


class SegModel(nn.Module):
    """seg.rs `SegModel` with use_depth and the FPN pixel decoder."""

    def __init__(self, shifted_pool=False):
        super().__init__()
        self.backbone_rgb = ResNet(3, shifted_pool)
        self.backbone_depth = ResNet(2, shifted_pool)
        self.sa_gate = nn.ModuleList(SaGate(c) for c in STAGE_CHANNELS)
        self.pixel_decoder = FpnDecoder(STAGE_CHANNELS, HIDDEN)
        self.predictor = TransformerDecoder(
            HIDDEN, HEADS, FFN, DECODER_LAYERS, QUERIES, NUM_CLASSES
        )

    def forward(self, rgb, depth):
        r = self.backbone_rgb.stem(rgb)
        d = self.backbone_depth.stem(depth)
        feats = []
        for s, gate in enumerate(self.sa_gate):
            r = self.backbone_rgb.stage(s, r)
            d = self.backbone_depth.stage(s, d)
            r, d, fused = gate(r, d)
            feats.append(fused)
        scales, mask_feat = self.pixel_decoder(feats)
        return self.predictor(scales, mask_feat)


# -------------------------------------------------------------------- loss


def sample_points(n, count, seed):
    """criterion.rs `sample_points`: the same xorshift64 stream of flat indices."""
    mask64 = (1 << 64) - 1
    s = ((seed * 0x9E3779B97F4A7C15) & mask64) | 1
    out = []
    for _ in range(count):
        s ^= (s << 13) & mask64
        s ^= s >> 7
        s ^= (s << 17) & mask64
        out.append(s % n)
    return torch.tensor(out, dtype=torch.long)


def match(class_logits, point_logits, point_targets, labels):
    """matcher.rs `match_queries`: (query indices, target indices)."""
    with torch.no_grad():
        probs = class_logits.softmax(dim=-1)
        x = point_logits
        p = x.shape[1]
        cost_class = -probs[:, labels]  # Q x M
        # Mean BCE over the points for every (query, target) pair.
        cost_bce = (F.softplus(-x) @ point_targets.T + F.softplus(x) @ (1 - point_targets).T) / p
        sig = x.sigmoid()
        cost_dice = 1 - (2 * sig @ point_targets.T + 1) / (
            sig.sum(1)[:, None] + point_targets.sum(1)[None, :] + 1
        )
        cost = W_CLASS * cost_class + W_BCE * cost_bce + W_DICE * cost_dice
    rows, cols = linear_sum_assignment(cost.numpy())
    return torch.as_tensor(rows, dtype=torch.long), torch.as_tensor(cols, dtype=torch.long)


def image_loss(class_logits, mask_logits, labels, target_masks, points, class_weight):
    """criterion.rs `image_loss` for one image and one decoder layer."""
    q, k1 = class_logits.shape
    pl = mask_logits.reshape(q, -1)[:, points]  # Q x P
    m = labels.shape[0]
    target_classes = torch.full((q,), k1 - 1, dtype=torch.long)
    if m == 0:
        return W_CLASS * F.cross_entropy(class_logits, target_classes, weight=class_weight)
    tp = target_masks.reshape(m, -1)[:, points]  # M x P
    qi, ti = match(class_logits.detach(), pl.detach(), tp, labels)
    target_classes[qi] = labels[ti]
    # Weighted mean: sum(w * nll) / sum(w), no-object weight 0.1, as ours.
    loss = W_CLASS * F.cross_entropy(class_logits, target_classes, weight=class_weight)
    sel, t = pl[qi], tp[ti]
    bce = F.binary_cross_entropy_with_logits(sel, t)
    sig = sel.sigmoid()
    dice = (1 - (2 * (sig * t).sum(1) + 1) / (sig.sum(1) + t.sum(1) + 1)).mean()
    return loss + W_BCE * bce + W_DICE * dice


def batch_loss(preds, targets, seed):
    """criterion.rs `batch_loss`: summed over images and every decoder layer, averaged over images."""
    _, _, h, w = preds[0][1].shape
    class_weight = torch.ones(NUM_CLASSES + 1)
    class_weight[-1] = NO_OBJECT
    total = torch.zeros(())
    for b, (labels, masks) in enumerate(targets):
        points = sample_points(h * w, POINTS, seed + b)
        for class_logits, mask_logits in preds:
            total = total + image_loss(
                class_logits[b], mask_logits[b], labels, masks, points, class_weight
            )
    return total / max(len(targets), 1)


# ---------------------------------------------------------------- timing


def inputs(batch, h, w):
    rgb = torch.randn(batch, 3, h, w)
    depth = torch.rand(batch, 2, h, w)
    return rgb, depth


def random_targets(batch, h, w, n=6):
    """Per image n random binary masks at 1/4 resolution with random labels."""
    out = []
    for _ in range(batch):
        labels = torch.randint(0, NUM_CLASSES, (n,))
        masks = (torch.rand(n, h // 4, w // 4) > 0.5).float()
        out.append((labels, masks))
    return out


def time_training(model, opt, batch, h, w, reps):
    model.train()
    rgb, depth = inputs(batch, h, w)
    targets = random_targets(batch, h, w)
    params = [p for p in model.parameters()]
    rows = []
    for step in range(reps + 1):  # the first is the warm-up
        t0 = time.perf_counter()
        preds, _ = model(rgb, depth)
        t1 = time.perf_counter()
        loss = batch_loss(preds, targets, seed=step)
        value = loss.item()
        t2 = time.perf_counter()
        loss.backward()
        t3 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(params, CLIP)
        opt.step()
        opt.zero_grad(set_to_none=True)
        t4 = time.perf_counter()
        if not math.isfinite(value):
            raise SystemExit(f"loss is {value} at {h}x{w}")
        if step > 0:
            rows.append([t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0])
    return [statistics.median(col) * 1e3 for col in zip(*rows)]


def time_inference(model, h, w, reps):
    model.eval()
    rgb, depth = inputs(1, h, w)
    times = []
    with torch.no_grad():
        for i in range(reps + 1):
            t0 = time.perf_counter()
            model(rgb, depth)
            if i > 0:
                times.append(time.perf_counter() - t0)
    ms = statistics.median(times) * 1e3
    return 1e3 / ms, ms


def count(model):
    trainable = sum(p.numel() for p in model.parameters())
    running = sum(
        b.numel()
        for name, b in model.named_buffers()
        if name.endswith("running_mean") or name.endswith("running_var")
    )
    return trainable, running


def check_names(model, path):
    """Compares names and shapes with a Rust safetensors file (header only)."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
    header.pop("__metadata__", None)
    ours = {
        k: list(v.shape)
        for k, v in model.state_dict().items()
        if not k.endswith("num_batches_tracked")
    }
    theirs = {k: v["shape"] for k, v in header.items()}
    missing = sorted(set(theirs) - set(ours))
    extra = sorted(set(ours) - set(theirs))
    shape = sorted(k for k in set(ours) & set(theirs) if ours[k] != theirs[k])
    if missing or extra or shape:
        print(f"names vs {path}: missing {missing[:5]}, extra {extra[:5]}, shape differs {shape[:5]}")
    else:
        print(f"names and shapes: all {len(ours)} tensors match {path}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument(
        "--shifted-pool",
        action="store_true",
        help="stem pool as nine shifted maxima (our Rust op) instead of F.max_pool2d",
    )
    ap.add_argument("--skip-240", action="store_true", help="leave out the 240x320 rows")
    ap.add_argument("--inference-only", action="store_true", help="leave out the training steps")
    ap.add_argument("--check-names", metavar="SAFETENSORS", help="compare with a Rust checkpoint")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = SegModel(shifted_pool=args.shifted_pool)
    trainable, running = count(model)
    total = trainable + running
    verdict = "matches" if total == RUST_VARMAP_COUNT else f"DIFFERS from {RUST_VARMAP_COUNT:,}"
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print(
        f"parameters: {trainable:,} trainable + {running:,} batch-norm running statistics"
        f" = {total:,} ({verdict} the Rust VarMap of cpu_small(20))"
    )
    print(f"stem pool: {'nine shifted maxima (as resnet.rs)' if args.shifted_pool else 'F.max_pool2d'}")
    if args.check_names:
        check_names(model, args.check_names)
    # torch.optim.AdamW decays every tensor, like optim.rs (decoupled, eps outside the sqrt).
    opt = torch.optim.AdamW(model.parameters(), lr=LR, weight_decay=WEIGHT_DECAY)

    train_sizes = [(128, 160), (256, 320)] + ([] if args.skip_240 else [(240, 320)])
    if args.inference_only:
        train_sizes = []
    infer_sizes = [(128, 160)] + ([] if args.skip_240 else [(240, 320)])
    star = lambda h: " *" if h % 32 else ""

    print(f"\nmedian of {args.reps} after one warm-up\n")
    print("| training step, batch 4 | forward ms | loss ms | backward ms | AdamW ms | total ms |")
    print("|---|---:|---:|---:|---:|---:|")
    for h, w in train_sizes:
        f, l, b, o, t = time_training(model, opt, 4, h, w, args.reps)
        print(f"| {h}x{w}{star(h)} | {f:.1f} | {l:.1f} | {b:.1f} | {o:.1f} | {t:.1f} |")
    print("\n| inference, batch 1 | frames/s | ms per frame |")
    print("|---|---:|---:|")
    for h, w in infer_sizes:
        fps, ms = time_inference(model, h, w, args.reps)
        print(f"| {h}x{w}{star(h)} | {fps:.1f} | {ms:.1f} |")
    print(
        "\nAdamW ms includes gradient clipping and zero_grad; total is the median of whole steps;"
        " inference is the network forward only (no panoptic post-processing)."
    )
    if not args.skip_240:
        print(
            "* 240 is not a multiple of 32: Rust SegModel::new refuses input_size [240, 320]."
            " The ops handle it (1/32 map 8x10, the FPN crops its 2x upsample, the 1/32"
            " attention mask is a nearest resize instead of an average pool), so this runs here."
        )


if __name__ == "__main__":
    main()
