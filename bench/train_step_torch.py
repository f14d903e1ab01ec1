#!/usr/bin/env python3
"""One unsupervised training step of dpvo's networks in PyTorch, timed by phase.

The reference point for `dpvo bench-train` (bench/README.md, "Training step").
It builds DepthNet and PoseNet of a preset (`tiny`'s widths by default) as
`host-trainer/src/learn/model/` does — the same layers, batch norm, DE modules and
heads — and times the same step as `host-trainer/src/learn/train/step.rs` on the
shipped stage-1 recipe (no residual field, no geometry term, occlusion mask,
photometric blur level 5, first-order smoothness, cycle terms):

  - DepthNet on the 3·B frames of B snippets (one call);
  - PoseNet on 3·B stacked snippets: [p,t,n], [n,p,t], [p,n,t] (one call);
  - four inverse warps (bilinear, border padding, align_corners=False) of
    [depth ; image ; blurred image], L1 + 3x3 SSIM at both levels,
    D_diff occlusion mask, edge-aware smoothness on the three disparities,
    rotation and translation cycle consistency;
  - backward, then one Adam step.

Phases are timed as dpvo bench-train times them: DepthNet forward alone,
PoseNet forward alone, the whole loss (forward), backward, optimizer;
"warps and losses" is the whole loss minus the two forwards.

Speed does not depend on the values: the frames are uniform random in [0, 1],
the weights He-initialised. PyTorch is a benchmark-only dependency
(`pip install torch`); nothing in the build or the tests uses it.

Usage: python3 bench/train_step_torch.py --threads T [--steps N] [--batch B] [--json]
"""

import argparse
import json
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

EPS = 1e-7
C1 = 0.01 ** 2
C2 = 0.03 ** 2
MIN_DEPTH = 1e-3

# `NetSpec::preset(Tiny)` (core/src/spec.rs).
TINY = dict(width=192, height=64, enc=[16, 16, 32, 64, 128], dec=[8, 8, 16, 32, 64],
            pose=[16, 16, 32, 64, 64], de_reduction=16, de_min_hidden=4,
            depth_scale=1.0, depth_offset=0.01, mean=0.45, std=0.225)


def de_hidden(spec, c):
    return max(c // max(spec["de_reduction"], 1), spec["de_min_hidden"], 1)


class ConvBn(nn.Module):
    """Conv (no bias) -> batch norm -> activation, padding k//2."""

    def __init__(self, cin, cout, k, s, act):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, s, k // 2, bias=False)
        self.bn = nn.BatchNorm2d(cout, eps=1e-5, momentum=0.1)
        self.act = act

    def linear(self, x):
        return self.bn(self.conv(x))

    def forward(self, x):
        y = self.linear(x)
        if self.act == "relu":
            return F.relu(y)
        if self.act == "elu":
            return F.elu(y)
        return y


class De(nn.Module):
    """Channel attention (avg + max pooling, shared MLP) then spatial attention."""

    def __init__(self, c, hid):
        super().__init__()
        self.fc1 = nn.Linear(c, hid)
        self.fc2 = nn.Linear(hid, c)
        self.spatial = nn.Conv2d(2, 1, 7, 1, 3)

    def mlp(self, v):
        return self.fc2(F.relu(self.fc1(v)))

    def forward(self, x):
        b, c = x.shape[:2]
        avg = x.mean(dim=(2, 3))
        mx = x.amax(dim=(2, 3))
        a_c = torch.sigmoid(self.mlp(avg) + self.mlp(mx)).reshape(b, c, 1, 1)
        f1 = x * a_c
        s = torch.cat([f1.mean(dim=1, keepdim=True), f1.amax(dim=1, keepdim=True)], 1)
        return f1 * torch.sigmoid(self.spatial(s))


class Block(nn.Module):
    def __init__(self, cin, cout, s):
        super().__init__()
        self.conv1 = ConvBn(cin, cout, 3, s, "relu")
        self.down = ConvBn(cin, cout, 1, s, None) if (s != 1 or cin != cout) else None
        self.conv2 = ConvBn(cout, cout, 3, 1, "relu")

    def forward(self, x):
        mid = self.conv1(x)
        short = self.down(x) if self.down is not None else x
        return F.relu(self.conv2.linear(mid) + short)


def up2(x):
    return F.interpolate(x, scale_factor=2, mode="nearest")


class DepthNet(nn.Module):
    def __init__(self, spec):
        super().__init__()
        self.spec = spec
        enc, dec = spec["enc"], spec["dec"]
        self.stem = ConvBn(3, enc[0], 7, 2, "relu")
        blocks, des = [], []
        c = enc[0]
        for stage in range(1, 5):
            s = 1 if stage == 1 else 2
            blocks += [Block(c, enc[stage], s), Block(enc[stage], enc[stage], 1)]
            c = enc[stage]
            des.append(De(c, de_hidden(spec, c)))
        self.blocks = nn.ModuleList(blocks)
        self.enc_de = nn.ModuleList(des)
        ups = []
        for i in reversed(range(5)):
            skip = enc[i - 1] if i > 0 else 0
            ups.append(nn.ModuleList([ConvBn(c, dec[i], 3, 1, "elu"), ConvBn(dec[i] + skip, dec[i], 3, 1, "elu"),
                                      De(dec[i], de_hidden(spec, dec[i]))]))
            c = dec[i]
        self.up = nn.ModuleList(ups)
        self.disp = nn.Conv2d(c, 1, 3, 1, 1)

    def forward(self, images):
        x = (images - self.spec["mean"]) / self.spec["std"]
        e0 = self.stem(x)
        x = F.max_pool2d(e0, 3, 2, 1)
        skips = [e0]
        for stage in range(4):
            x = self.blocks[2 * stage + 1](self.blocks[2 * stage](x))
            x = self.enc_de[stage](x)
            skips.append(x)
        for k, (conv0, conv1, de) in enumerate(self.up):
            i = 4 - k
            x = up2(conv0(x))
            if i > 0:
                x = torch.cat([x, skips[i - 1]], 1)
            x = de(conv1(x))
        return F.softplus(self.disp(x)) * self.spec["depth_scale"] + self.spec["depth_offset"]


class PoseNet(nn.Module):
    def __init__(self, spec):
        super().__init__()
        self.spec = spec
        q = spec["pose"]
        widths = [q[0], q[1], q[2], q[2], q[3], q[3], q[4], q[4]]
        ks = [(7, 2), (5, 2), (3, 2), (3, 1), (3, 2), (3, 1), (3, 2), (3, 1)]
        layers, c = [], 9
        for (k, s), w in zip(ks, widths):
            layers.append(ConvBn(c, w, k, s, "relu"))
            c = w
        self.enc = nn.Sequential(*layers)
        self.head = nn.Conv2d(c, 12, 1)
        self.rot_log_scale = nn.Parameter(torch.tensor([0.01]).log())
        self.trans_log_scale = nn.Parameter(torch.tensor([0.01]).log())

    def forward(self, prev, target, nxt):
        x = (torch.cat([prev, target, nxt], 1) - self.spec["mean"]) / self.spec["std"]
        m = self.head(self.enc(x)).mean(dim=(2, 3))
        r, t = self.rot_log_scale.exp().expand(3), self.trans_log_scale.exp().expand(3)
        m = (m * torch.cat([r, t, r, t])).reshape(-1, 2, 2, 3)
        return m[:, :, 0], m[:, :, 1]  # rotations, translations [B, 2, 3]


def so3_exp(r):
    b = r.shape[0]
    theta = (r.pow(2).sum(1, keepdim=True) + 1e-12).sqrt()
    a = theta.sin() / theta
    half = (theta * 0.5).sin()
    c = half * half * 2.0 / theta.pow(2)
    z = torch.zeros_like(r[:, :1])
    x, y, w = r[:, :1], r[:, 1:2], r[:, 2:3]
    k = torch.cat([z, -w, y, w, z, -x, -y, x, z], 1).reshape(b, 3, 3)
    eye = torch.eye(3).expand(b, 3, 3)
    return eye + k * a.reshape(b, 1, 1) + (k @ k) * c.reshape(b, 1, 1)


def box_blur(x, k):
    x = F.avg_pool2d(x, (1, k), 1, (0, k // 2), count_include_pad=False)
    return F.avg_pool2d(x, (k, 1), 1, (k // 2, 0), count_include_pad=False)


def ssim(x, y):
    mx, my = box_blur(x, 3), box_blur(y, 3)
    sxx = box_blur(x * x, 3) - mx * mx
    syy = box_blur(y * y, 3) - my * my
    sxy = box_blur(x * y, 3) - mx * my
    return ((2 * mx * my + C1) * (2 * sxy + C2)) / ((mx * mx + my * my + C1) * (sxx + syy + C2))


def photometric_error(a, b, alpha=0.85):
    l1 = (a - b).abs().mean(1, keepdim=True)
    s = ((1 - ssim(a, b)) * 0.5).clamp(0, 1).mean(1, keepdim=True)
    return s * alpha + l1 * (1 - alpha)


def masked_mean(x, m):
    return (x * m).sum() / (m.sum() + EPS)


def smoothness(disp, img):
    d = disp / (disp.mean(dim=(2, 3), keepdim=True) + EPS)
    dx, dy = (d[..., 1:] - d[..., :-1]).abs(), (d[..., 1:, :] - d[..., :-1, :]).abs()
    ix = (img[..., 1:] - img[..., :-1]).abs().mean(1, keepdim=True)
    iy = (img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True)
    return (dx * (-ix).exp()).mean() + (dy * (-iy).exp()).mean()


class Camera:
    def __init__(self, b, h, w, fx, fy, cx, cy):
        self.h, self.w = h, w
        self.fx, self.fy, self.cx, self.cy = (torch.full((b, 1, 1), v) for v in (fx, fy, cx, cy))
        u = (torch.arange(h * w) % w).float() + 0.5
        v = (torch.arange(h * w) // w).float() + 0.5
        self.u, self.v = u.reshape(1, 1, -1), v.reshape(1, 1, -1)


def inverse_warp(source, depth, rot, trans, cam):
    b, _, h, w = depth.shape
    d = depth.reshape(b, 1, h * w)
    rays = torch.cat([(cam.u - cam.cx) / cam.fx, (cam.v - cam.cy) / cam.fy, torch.ones(b, 1, h * w)], 1)
    ps = rot @ (rays * d) + trans.reshape(b, 3, 1)
    x, y, z = ps[:, :1], ps[:, 1:2], ps[:, 2:3]
    zc = z.clamp_min(MIN_DEPTH)
    xi = x / zc * cam.fx + cam.cx
    eta = y / zc * cam.fy + cam.cy
    grid = torch.cat([xi * (2 / w) - 1, eta * (2 / h) - 1], 1).reshape(b, 2, h, w).permute(0, 2, 3, 1)
    inside = (xi >= 0) & (xi <= w) & (eta >= 0) & (eta <= h) & (z > MIN_DEPTH)
    in_view = inside.float().reshape(b, 1, h, w)
    sampled = F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=False)
    return sampled, z.reshape(b, 1, h, w), in_view


def direction(ref_levels, ref_depth, src_levels, src_depth, rot, trans, cam, d_n=0.15):
    sampled, proj, in_view = inverse_warp(torch.cat([src_depth] + src_levels, 1), ref_depth, rot, trans, cam)
    sd = sampled[:, :1]
    diff = (proj - sd).abs() / (proj.clamp_min(EPS) + sd.clamp_min(EPS))
    mask = in_view * (diff < d_n).float()
    pe = sum(photometric_error(r, sampled[:, 1 + 3 * i:4 + 3 * i]) for i, r in enumerate(ref_levels)) / len(ref_levels)
    return masked_mean(pe, mask), masked_mean(diff, in_view)


def cycle(r_fw, t_fw, r_bw, t_bw, mask):
    b = r_fw.shape[0]
    rf, rb = so3_exp(r_fw), so3_exp(r_bw)
    eye = torch.eye(3).expand(b, 3, 3)
    sq = lambda m: m.pow(2).sum(dim=(1, 2))
    rot = (sq(rb @ rf - eye) / (sq(rf - eye) + sq(rb - eye) + EPS)).mean()
    back = rb @ t_fw.reshape(b, 3, 1) + t_bw.reshape(b, 3, 1)
    err = (back.pow(2).sum(1) / (t_fw.pow(2).sum(1, keepdim=True).reshape(b, 1) + t_bw.pow(2).sum(1).reshape(b, 1) + EPS))
    return rot, masked_mean(err.reshape(b, 1, 1, 1).expand_as(mask), mask)


def losses(depth_net, pose_net, batch, cam):
    p, t, n = batch
    b = t.shape[0]
    depths = depth_net(torch.cat([p, t, n], 0))
    d_p, d_t, d_n = depths[:b], depths[b:2 * b], depths[2 * b:]
    rot, trans = pose_net(torch.cat([p, n, p], 0), torch.cat([t, p, n], 0), torch.cat([n, t, t], 0))
    r_tp, r_tn, r_pt, r_nt = rot[:b, 0], rot[:b, 1], rot[b:2 * b, 1], rot[2 * b:, 1]
    t_tp, t_tn, t_pt, t_nt = trans[:b, 0], trans[:b, 1], trans[b:2 * b, 1], trans[2 * b:, 1]
    g = (0.45 / t.mean(dim=(1, 2, 3), keepdim=True).clamp_min(EPS)).clamp(1.0, 10.0).detach()
    i_p, i_t, i_n = p * g, t * g, n * g
    lv = lambda im: [im, box_blur(im, 5)]
    l_p, l_t, l_n = lv(i_p), lv(i_t), lv(i_n)
    dirs = [
        direction(l_t, d_t, l_p, d_p, so3_exp(r_tp), t_tp, cam),
        direction(l_t, d_t, l_n, d_n, so3_exp(r_tn), t_tn, cam),
        direction(l_p, d_p, l_t, d_t, so3_exp(r_pt), t_pt, cam),
        direction(l_n, d_n, l_t, d_t, so3_exp(r_nt), t_nt, cam),
    ]
    photo = sum(d[0] for d in dirs) / 4
    geo = sum(d[1] for d in dirs) / 4
    disp = lambda d: 1.0 / d.clamp_min(EPS)
    smooth = (smoothness(disp(d_p), i_p) + smoothness(disp(d_t), i_t) + smoothness(disp(d_n), i_n)) / 3
    ones = torch.ones_like(d_t)
    cr1, ct1 = cycle(r_tp, t_tp, r_pt, t_pt, ones)
    cr2, ct2 = cycle(r_tn, t_tn, r_nt, t_nt, ones)
    return photo + 0.01 * smooth + 0.0 * geo + 1e-3 * (cr1 + cr2) / 2 + 1e-2 * (ct1 + ct2) / 2


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.set_num_interop_threads(1)
    torch.manual_seed(1)
    spec = TINY
    h, w, b = spec["height"], spec["width"], a.batch
    depth_net, pose_net = DepthNet(spec), PoseNet(spec)
    params = list(depth_net.parameters()) + list(pose_net.parameters())
    opt = torch.optim.Adam(params, lr=1e-3, betas=(0.9, 0.999), eps=1e-8)
    # `Intrinsics::kitti_like` in continuous coordinates (centre of pixel 0 at 0.5).
    f = 718.856 / 1241.0 * w
    cam = Camera(b, h, w, f, f, w / 2, h / 2)
    batch = [torch.rand(b, 3, h, w) for _ in range(3)]
    p, t, n = batch
    phases = {k: [] for k in ("depth_forward", "pose_forward", "loss_forward", "backward", "optimizer", "step")}
    for it in range(a.steps + 1):
        t0 = time.perf_counter()
        depth_net(torch.cat([p, t, n], 0))
        t1 = time.perf_counter()
        pose_net(torch.cat([p, n, p], 0), torch.cat([t, p, n], 0), torch.cat([n, t, t], 0))
        t2 = time.perf_counter()
        total = losses(depth_net, pose_net, batch, cam)
        t3 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        total.backward()
        t4 = time.perf_counter()
        opt.step()
        t5 = time.perf_counter()
        if it == 0:
            continue  # warm-up
        phases["depth_forward"].append(t1 - t0)
        phases["pose_forward"].append(t2 - t1)
        phases["loss_forward"].append(t3 - t2)
        phases["backward"].append(t4 - t3)
        phases["optimizer"].append(t5 - t4)
        phases["step"].append(t5 - t2)
    med = {k: 1e3 * statistics.median(v) for k, v in phases.items()}
    out = {
        "engine": "pytorch",
        "version": torch.__version__,
        "threads": a.threads,
        "batch": b,
        "steps": a.steps,
        "step_ms": med["step"],
        "steps_per_s": 1e3 / med["step"],
        "depth_forward_ms": med["depth_forward"],
        "pose_forward_ms": med["pose_forward"],
        "warps_losses_ms": med["loss_forward"] - med["depth_forward"] - med["pose_forward"],
        "loss_forward_ms": med["loss_forward"],
        "backward_ms": med["backward"],
        "optimizer_ms": med["optimizer"],
        "params": sum(x.numel() for x in params),
    }
    if a.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>18}: {v:.2f}" if isinstance(v, float) else f"{k:>18}: {v}")


if __name__ == "__main__":
    main()
