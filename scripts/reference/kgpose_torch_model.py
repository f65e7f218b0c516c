"""KGposeNet and its training losses in plain PyTorch: a line-by-line statement of nn/kgpose/kgpose_net.cpp and its
parts (resnet34, pspnet, randla_net, attention, fusion, graph_embedding, knn_graph, segment_pool, heads, rotation)
and of train/losses.cpp + train/pose_loss.cpp, with the same module names, so that a kgpose state_dict loads
key for key with strict=True. Used by kgpose_torch.py (parity and speed side by side, issue 9).

Conventions copied from the C++ (and checked by the parity run):
  - BatchNorm: eps 1e-5 / momentum cfg.bn_momentum (0.1) everywhere except RandLA-Net's shared MLPs (eps 1e-6,
    momentum 0.99, FFB6D's port) and the ResNet34 / PSP-upsample BNs (torch defaults).
  - Max reductions use torch.max(dim) (gradient to the first maximal index, as the C++ ops), never amax.
  - The feature-space k-NN puts the point itself first, then ascending squared distance; ties by lower index.
"""
import math

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def ch(c, m):  # std::lround(c * m), at least 1 (Python's round() is banker's rounding)
    return max(1, int(math.floor(c * m + 0.5)))


def gather_neighbors(feats, idx):
    """feats (B, C, N), idx (B, M, K) i64 -> (B, C, M, K)."""
    B, C, _ = feats.shape
    _, M, K = idx.shape
    return torch.gather(feats, 2, idx.reshape(B, 1, M * K).expand(B, C, M * K)).view(B, C, M, K)


def gather_points(feats, idx):
    """feats (B, C, N), idx (B, M) -> (B, C, M)."""
    B, C, _ = feats.shape
    return torch.gather(feats, 2, idx.unsqueeze(1).expand(B, C, idx.shape[1]))


def pointwise(x, w, b=None):
    """1x1 convolution of (B, C, ...) with a (O, C, 1, ...) weight (kgpose's pointwise_conv)."""
    w2 = w.reshape(w.shape[0], w.shape[1])
    if x.dim() == 3:
        return F.conv1d(x, w2.unsqueeze(2), b)
    return F.conv2d(x, w2.view(w2.shape[0], w2.shape[1], 1, 1), b)


# ---------------------------------------------------------------- RGB branch (ResNet34-PSP)
class BasicBlock(nn.Module):
    def __init__(self, cin, planes, stride):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.downsample = None
        if stride != 1 or cin != planes:
            self.downsample = nn.Sequential(nn.Conv2d(cin, planes, 1, stride, 0, bias=False), nn.BatchNorm2d(planes))

    def forward(self, x):
        out = F.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return F.relu(out + (self.downsample(x) if self.downsample is not None else x))


class ResNet34(nn.Module):
    def __init__(self, w):
        super().__init__()
        self.w = w
        self.conv1 = nn.Conv2d(3, w, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(w)
        cin = w
        for i, (blocks, stride) in enumerate(zip([3, 4, 6, 3], [1, 2, 1, 1])):  # FFB6D: output stride 8
            planes = w << i
            layers = []
            for b in range(blocks):
                layers.append(BasicBlock(cin, planes, stride if b == 0 else 1))
                cin = planes
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))

    def stem(self, x):
        return F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)


class PspModule(nn.Module):
    def __init__(self, features, out_features, sizes=(1, 2, 3, 6)):
        super().__init__()
        self.stages = nn.ModuleList(
            [nn.Sequential(nn.AdaptiveAvgPool2d((s, s)), nn.Conv2d(features, features, 1, bias=False)) for s in sizes])
        self.bottleneck = nn.Conv2d(features * (len(sizes) + 1), out_features, 1)

    def forward(self, x):
        h, w = x.shape[2], x.shape[3]
        priors = [F.interpolate(st(x), size=(h, w), mode="bilinear", align_corners=False) for st in self.stages]
        return F.relu(self.bottleneck(torch.cat(priors + [x], 1)))


class PspUpsample(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = nn.Sequential(nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
                                  nn.Conv2d(cin, cout, 3, padding=1), nn.BatchNorm2d(cout), nn.PReLU())

    def forward(self, x):
        return self.conv(x)


class RgbBranch(nn.Module):
    def __init__(self, m, drop_1, drop_2):
        super().__init__()
        self.feats = ResNet34(ch(64, m))
        rc = [self.feats.w << i for i in range(4)]
        self.psp = PspModule(rc[3], ch(1024, m))
        self.drop_1 = nn.Dropout2d(drop_1)
        self.up_1 = PspUpsample(ch(1024, m), ch(256, m))
        self.up_2 = PspUpsample(ch(256, m), ch(64, m))
        self.up_3 = PspUpsample(ch(64, m), ch(64, m))
        self.drop_2 = nn.Dropout2d(drop_2)
        setattr(self, "final", nn.Sequential(nn.Conv2d(ch(64, m), ch(64, m), 1), nn.LogSoftmax(1)))
        self.ds_channels = [rc[0], rc[1], rc[3], ch(1024, m)]
        self.up_channels = [ch(256, m), ch(64, m), ch(64, m), ch(64, m)]

    def pre(self, x):
        return self.feats.stem(x)

    def ds_stage(self, i, x):
        f = self.feats
        return [lambda: f.layer1(x), lambda: f.layer2(x), lambda: f.layer4(f.layer3(x)),
                lambda: self.drop_1(self.psp(x))][i]()

    def up_stage(self, i, x):
        fin = getattr(self, "final")
        return [lambda: self.drop_2(self.up_1(x)), lambda: self.drop_2(self.up_2(x)), lambda: fin(x),
                lambda: fin(self.up_3(x))][i]()


# ---------------------------------------------------------------- point branch (RandLA-Net, FFB6D's port)
class BnHolder(nn.Module):
    def __init__(self, bn):
        super().__init__()
        self.bn = bn


class SharedMlp(nn.Module):
    def __init__(self, cin, cout, rc, bn=True, act="leaky", conv1d=False):
        super().__init__()
        self.act, self.conv1d = act, conv1d
        self.conv = nn.Conv1d(cin, cout, 1, bias=not bn) if conv1d else nn.Conv2d(cin, cout, 1, bias=not bn)
        if bn:
            cls = nn.BatchNorm1d if conv1d else nn.BatchNorm2d
            self.bn = BnHolder(cls(cout, eps=rc["bn_eps"], momentum=rc["bn_momentum"]))
        else:
            self.bn = None

    def forward(self, x):
        y = pointwise(x, self.conv.weight, self.conv.bias)
        if self.bn is not None:
            if not self.conv1d and y.dim() == 3:
                y = self.bn.bn(y.unsqueeze(3)).squeeze(3)
            else:
                y = self.bn.bn(y)
        if self.act == "leaky":
            return F.leaky_relu(y, 0.2)
        return y


class AttPooling(nn.Module):
    def __init__(self, d_in, d_out, rc):
        super().__init__()
        self.fc = nn.Conv2d(d_in, d_in, 1, bias=False)
        self.mlp = SharedMlp(d_in, d_out, rc)

    def forward(self, f):
        scores = F.softmax(pointwise(f, self.fc.weight), dim=3)
        return self.mlp((f * scores).sum(3))


def relative_pos_encoding(xyz, neigh_idx):
    B, N, _ = xyz.shape
    K = neigh_idx.shape[2]
    pts = xyz.detach().transpose(1, 2)
    nbr = gather_neighbors(pts, neigh_idx)
    tile = pts.unsqueeze(3).expand(B, 3, N, K)
    rel = tile - nbr
    dis = torch.sqrt((rel * rel).sum(1, keepdim=True))
    return torch.cat([dis, rel, tile, nbr], 1)


class BuildingBlock(nn.Module):
    def __init__(self, d_out, rc):
        super().__init__()
        self.mlp1 = SharedMlp(10, d_out // 2, rc)
        self.att_pooling_1 = AttPooling(d_out, d_out // 2, rc)
        self.mlp2 = SharedMlp(d_out // 2, d_out // 2, rc)
        self.att_pooling_2 = AttPooling(d_out, d_out, rc)

    def forward(self, xyz, feature, neigh_idx):
        f_xyz = self.mlp1(relative_pos_encoding(xyz, neigh_idx))
        f_agg = self.att_pooling_1(torch.cat([gather_neighbors(feature, neigh_idx), f_xyz], 1))
        f_xyz = self.mlp2(f_xyz)
        return self.att_pooling_2(torch.cat([gather_neighbors(f_agg, neigh_idx), f_xyz], 1))


class DilatedResBlock(nn.Module):
    def __init__(self, d_in, d_out, rc):
        super().__init__()
        self.mlp1 = SharedMlp(d_in, d_out // 2, rc)
        self.lfa = BuildingBlock(d_out, rc)
        self.mlp2 = SharedMlp(d_out, 2 * d_out, rc, act="none")
        self.shortcut = SharedMlp(d_in, 2 * d_out, rc, act="none")

    def forward(self, feature, xyz, neigh_idx):
        f = self.mlp2(self.lfa(xyz, self.mlp1(feature), neigh_idx))
        return F.leaky_relu(f + self.shortcut(feature), 0.2)


class RandlaNet(nn.Module):
    def __init__(self, rc):
        super().__init__()
        d_out, L = rc["d_out"], len(rc["d_out"])
        self.fc0 = SharedMlp(rc["in_c"], 8, rc, conv1d=True)
        blocks, d_in = [], 8
        for i in range(L):
            blocks.append(DilatedResBlock(d_in, d_out[i], rc))
            d_in = 2 * d_out[i]
        self.dilated_res_blocks = nn.ModuleList(blocks)
        dec, d = [], d_in
        for j in range(L):
            if j < L - 1:
                cin, cout = d + 2 * d_out[L - j - 2], 2 * d_out[L - j - 2]
            else:
                cin, cout = 4 * d_out[0], 2 * d_out[0]
            dec.append(SharedMlp(cin, cout, rc))
            d = cout
        self.decoder_blocks = nn.ModuleList(dec)
        self.ds_channels = [2 * d for d in d_out]
        self.up_channels = [2 * d_out[L - j - 2] if j < L - 1 else 2 * d_out[0] for j in range(L)]

    def up_stage(self, j, skip, feature, interp_idx):
        return self.decoder_blocks[j](torch.cat([skip, nearest_interpolation(feature, interp_idx)], 1))


def random_sample(feature, sub_idx):
    return gather_neighbors(feature, sub_idx).max(3)[0]


def nearest_interpolation(feature, interp_idx):
    return gather_points(feature, interp_idx.squeeze(2))


# ---------------------------------------------------------------- attention (paper eq. 1) and fusion
class Attention(nn.Module):
    def __init__(self, image, cx, cy, reduction, spatial_kernel, momentum):
        super().__init__()
        self.image = image
        hidden = max(cx // reduction, 1)
        if image:
            self.conv = nn.Conv2d(cx + cy, cx, 1, bias=False)
            self.bn = nn.BatchNorm2d(cx, momentum=momentum)
        else:
            self.conv = nn.Conv1d(cx + cy, cx, 1, bias=False)
            self.bn = nn.BatchNorm1d(cx, momentum=momentum)
        self.channel_gate = nn.Module()
        self.channel_gate.mlp = nn.Sequential(nn.Linear(cx, hidden), nn.ReLU(), nn.Linear(hidden, cx))
        self.spatial_gate = nn.Module()
        if image:
            k = spatial_kernel
            self.spatial_gate.conv = nn.Conv2d(2, 1, k, padding=k // 2, bias=False)
            self.spatial_gate.bn = nn.BatchNorm2d(1, momentum=momentum)
        else:
            self.spatial_gate.conv = nn.Conv1d(2, 1, 1, bias=False)
            self.spatial_gate.bn = nn.BatchNorm1d(1, momentum=momentum)

    def forward(self, x, y):
        z = self.bn(self.conv(torch.cat([x, y], 1)))
        B, C = z.shape[:2]
        flat = z.reshape(B, C, -1)
        mlp = self.channel_gate.mlp
        gate = torch.sigmoid(mlp(flat.mean(2)) + mlp(flat.max(2)[0]))
        z = z * gate.reshape((B, C) + (1,) * (z.dim() - 2))
        maps = torch.cat([z.mean(1, keepdim=True), z.max(1, keepdim=True)[0]], 1)
        s = torch.sigmoid(self.spatial_gate.bn(self.spatial_gate.conv(maps)))
        return F.mish(x + z * s)


class FusionStage(nn.Module):
    def __init__(self, cr, cp, crgbd, reduction, kernel, momentum):
        super().__init__()
        self.cr, self.cp = cr, cp
        self.r2p_conv = nn.Conv1d(cr, cp, 1, bias=False)
        self.r2p_bn = nn.BatchNorm1d(cp, momentum=momentum)
        self.p2r_conv = nn.Conv1d(cp, cr, 1, bias=False)
        self.p2r_bn = nn.BatchNorm1d(cr, momentum=momentum)
        self.rgb_att = Attention(True, cr, cr, reduction, kernel, momentum)
        self.pt_att = Attention(False, cp, cp, reduction, kernel, momentum)
        self.rgbd_conv = nn.Conv1d(cp + cr, crgbd, 1, bias=False)
        self.rgbd_bn = nn.BatchNorm1d(crgbd, momentum=momentum)

    def forward(self, rgb, pt, r2p_idx, p2r_idx):
        B, _, H, W = rgb.shape
        rgb_flat = rgb.reshape(B, self.cr, H * W)
        r2p = F.relu(self.r2p_bn(self.r2p_conv(gather_neighbors(rgb_flat, r2p_idx).max(3)[0])))
        p2r_pix = gather_neighbors(pt, p2r_idx).max(3)[0]  # (B, Cp, H*W)
        p2r = F.relu(self.p2r_bn(self.p2r_conv(p2r_pix))).reshape(B, self.cr, H, W)
        rgb2 = self.rgb_att(rgb, p2r)
        pt2 = self.pt_att(pt, r2p)
        rgb_at_pts = gather_points(rgb2.reshape(B, self.cr, H * W), r2p_idx[:, :, 0])
        rgbd = F.mish(self.rgbd_bn(self.rgbd_conv(torch.cat([pt2, rgb_at_pts], 1))))
        return rgb2, pt2, rgbd


# ---------------------------------------------------------------- heads and graph embeddings
class ConvBnMish(nn.Module):
    def __init__(self, cin, cout, momentum):
        super().__init__()
        self.conv = nn.Conv1d(cin, cout, 1, bias=False)
        self.bn = nn.BatchNorm1d(cout, momentum=momentum)

    def forward(self, x):
        return F.mish(self.bn(self.conv(x)))


class PointHead(nn.Module):
    def __init__(self, cin, hidden, cout, momentum):
        super().__init__()
        layers, c = [], cin
        for h in hidden:
            layers.append(ConvBnMish(c, h, momentum))
            c = h
        layers.append(nn.Conv1d(c, cout, 1, bias=True))
        self.layers = nn.Sequential(*layers)

    def forward(self, x):
        return self.layers(x)


def knn_feature_graph(x, k, chunk=2048):
    """k nearest neighbours in feature space: x (B, C, N) -> (B, N, k) i64, the point itself first (its distance
    forced to -inf), then ascending |x_i|^2 - 2 x_i.x_j + |x_j|^2 by topk over row blocks of `chunk` (memory
    O(chunk N), as the C++). topk does not promise the lower index on exact ties; the parity run uses the C++ tables
    and checks these against them."""
    x = x.detach()
    B, _, N = x.shape
    sq = (x * x).sum(1)
    outs = []
    for r0 in range(0, N, chunk):
        r1 = min(N, r0 + chunk)
        d = sq[:, r0:r1, None] + sq[:, None, :] - 2 * torch.bmm(x[:, :, r0:r1].transpose(1, 2), x)
        rows = torch.arange(r1 - r0)
        d[:, rows, rows + r0] = -math.inf
        outs.append(d.topk(k, dim=2, largest=False, sorted=True)[1])
    return torch.cat(outs, 1)


class EdgeConv(nn.Module):
    def __init__(self, cin, cout, momentum):
        super().__init__()
        self.theta = nn.Conv2d(cin, cout, 1, bias=False)
        self.phi = nn.Conv2d(cin, cout, 1, bias=False)
        self.bn = nn.BatchNorm2d(cout, momentum=momentum)

    def forward(self, x, idx):
        M = idx.shape[1]
        tx = pointwise(x, self.theta.weight)
        px = pointwise(x[:, :, :M], self.phi.weight)
        e = (tx[:, :, :M] + px).unsqueeze(3) - gather_neighbors(tx, idx)  # theta (x_i - x_j) + phi x_i
        return F.mish(self.bn(e)).max(3)[0]


class KeypointGraphEmbedding(nn.Module):
    def __init__(self, out):
        super().__init__()
        self.linear = nn.Linear(12, out)

    def forward(self, kp, model):
        v = torch.cat([kp, model], 3)
        c = v.mean(2, keepdim=True)
        h = F.mish(self.linear(torch.cat([v - c, v], 3)))
        return h.max(2)[0].permute(0, 2, 1).contiguous()


class LocalGraphEmbedding(nn.Module):
    def __init__(self, cin, width, layers, k, sparse_ratio, out, momentum):
        super().__init__()
        self.k, self.sparse_ratio = k, sparse_ratio
        mods = []
        for l in range(layers):
            m = nn.Module()
            c = cin if l == 0 else width
            m.dense = EdgeConv(c, width, momentum)
            m.sparse = EdgeConv(c, width, momentum)
            m.fuse = nn.Conv1d(2 * width, width, 1, bias=False)
            m.fuse_bn = nn.BatchNorm1d(width, momentum=momentum)
            mods.append(m)
        self.layers = nn.ModuleList(mods)
        self.mlp = nn.Conv1d(layers * width, out, 1, bias=False)
        self.mlp_bn = nn.BatchNorm1d(out, momentum=momentum)
        self.given_knn = None  # parity: [(dense, sparse)] per layer, the C++ tables
        self.record = None     # parity: a list to receive each layer's (dense, sparse) input features

    def forward(self, x, up_idx):
        N = x.shape[2]
        M = N // self.sparse_ratio
        outs, h = [], x
        for l, L in enumerate(self.layers):
            hs = h[:, :, :M]
            if self.given_knn is not None:
                kd, ks = self.given_knn[l]
            else:
                kd, ks = knn_feature_graph(h, self.k), knn_feature_graph(hs, self.k)
            if self.record is not None:
                self.record.append((h.detach(), hs.detach()))
            dense = L.dense(h, kd)
            up = gather_points(L.sparse(hs, ks), up_idx.squeeze(2))
            h = F.mish(L.fuse_bn(L.fuse(torch.cat([dense, up], 1))))
            outs.append(h)
        return F.mish(self.mlp_bn(self.mlp(torch.cat(outs, 1))))


def segment_pool(feats, labels, num_classes, include_background):
    """[feats ; segment mean ; segment max] (B, 3D, N): the mean by a one-hot GEMM, the max per present class with
    torch.max (gradient to the first arg-max point, as the C++)."""
    B, D, N = feats.shape
    onehot = F.one_hot(labels, num_classes).to(feats.dtype)  # (B, N, C)
    if not include_background:
        onehot[:, :, 0] = 0
    counts = onehot.sum(1, keepdim=True).clamp(min=1.0)
    seg_mean = torch.bmm(feats, onehot) / counts
    maxes = []
    for b in range(B):
        cols = [feats.new_zeros(D)] * num_classes
        for c in torch.unique(labels[b]).tolist():
            if c == 0 and not include_background:
                continue
            cols[c] = feats[b][:, labels[b] == c].max(1)[0]
        maxes.append(torch.stack(cols, 1))
    seg_max = torch.stack(maxes, 0)
    mean_pt, max_pt = gather_points(seg_mean, labels), gather_points(seg_max, labels)
    return torch.cat([feats, mean_pt, max_pt], 1)


def rotation_from_6d(r6, eps=1e-8):
    r1, r2 = r6[..., 0:3], r6[..., 3:6]
    ex = r6.new_tensor([1.0, 0.0, 0.0])
    small1 = r1.detach().norm(dim=-1, keepdim=True) < eps
    r1s = torch.where(small1, ex, r1)
    R1 = r1s / r1s.norm(dim=-1, keepdim=True)
    c = torch.cross(R1, r2, dim=-1)
    with torch.no_grad():
        small2 = c.norm(dim=-1, keepdim=True) < eps
        a = R1.abs()
        e = torch.eye(3, dtype=r6.dtype)[a.argmin(-1)]  # the least aligned axis (first on ties)
        c_alt = torch.cross(R1, e, dim=-1)
    cs = torch.where(small2, c_alt, c)
    R3 = cs / cs.norm(dim=-1, keepdim=True)
    R2 = torch.cross(R3, R1, dim=-1)
    return torch.stack([R1, R2, R3], -1)


class KGposeNet(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.c = c
        mom, red, ker = c["bn_momentum"], c["attention_reduction"], c["attention_spatial_kernel"]
        self.cnn = RgbBranch(c["rgb_width_mult"], c.get("rgb_drop_1", 0.0), c.get("rgb_drop_2", 0.0))
        self.rndla = RandlaNet(c["randla"])
        rgb_ds, rgb_up = self.cnn.ds_channels, self.cnn.up_channels
        pt_ds, pt_up = self.rndla.ds_channels, self.rndla.up_channels
        ds, up = c["ds_rgbd_channels"], c["up_rgbd_channels"]
        pa = lambda cx, cy: Attention(False, cx, cy, red, ker, mom)
        self.ds_fusion = nn.ModuleList([FusionStage(rgb_ds[i], pt_ds[i], ds[i], red, ker, mom) for i in range(4)])
        self.ds_short = nn.ModuleList([pa(ds[i], ds[i - 1]) for i in range(1, 4)])
        self.up_fusion = nn.ModuleList([FusionStage(rgb_up[j], pt_up[j], up[j], red, ker, mom) for j in range(3)])
        self.up_short = nn.ModuleList([pa(up[j], ds[3] if j == 0 else up[j - 1]) for j in range(3)])
        self.up_long = nn.ModuleList([pa(up[j], ds[2 - j]) for j in range(3)])
        fc = c["final_rgbd_channels"]
        self.final_conv = nn.Conv1d(pt_up[3] + rgb_up[3], fc, 1, bias=False)
        self.final_bn = nn.BatchNorm1d(fc, momentum=mom)
        self.final_short = pa(fc, up[2])
        K = c["num_keypoints"]
        self.seg_head = PointHead(fc, c["seg_hidden"], c["num_classes"], mom)
        self.kp_head = PointHead(fc, c["kp_hidden"], K * 3, mom)
        self.kp_graph = KeypointGraphEmbedding(c["kp_graph_channels"])
        self.local_graph = LocalGraphEmbedding(fc + c["kp_graph_channels"], c["graph_width"], c["graph_layers"],
                                               c["graph_k"], c["graph_sparse_ratio"], c["graph_out"], mom)
        self.rot_head = PointHead(3 * c["graph_out"], c["rot_hidden"], 6, mom)
        self.trans_head = PointHead(3 * c["graph_out"], c["trans_hidden"], 3, mom)
        self.register_buffer("model_keypoints", torch.zeros(c["num_classes"], K, 3))

    def forward(self, inp):
        c = self.c
        B, _, H, W = inp["rgb"].shape
        K = c["num_keypoints"]
        rgb = self.cnn.pre(inp["rgb"])
        pt = self.rndla.fc0(inp["features"])
        pt_skip, rgbd_ds = [None] * 4, [None] * 4
        for i in range(4):
            rgb0 = self.cnn.ds_stage(i, rgb)
            enc = self.rndla.dilated_res_blocks[i](pt, inp[f"xyz.{i}"], inp[f"neigh_idx.{i}"])
            if i == 0:
                pt_enc0 = enc
            sampled = random_sample(enc, inp[f"sub_idx.{i}"])
            rgb, pt, rgbd = self.ds_fusion[i](rgb0, sampled, inp[f"r2p_ds.{i}"], inp[f"p2r_ds.{i}"])
            pt_skip[i] = pt
            if i > 0 and c["short_skips"]:
                rgbd = self.ds_short[i - 1](rgbd, random_sample(rgbd_ds[i - 1], inp[f"sub_idx.{i}"]))
            rgbd_ds[i] = rgbd
        rgbd_prev = rgbd_ds[3]
        for j in range(3):
            lvl = 3 - j
            rgb0 = self.cnn.up_stage(j, rgb)
            dec = self.rndla.up_stage(j, pt_skip[lvl - 1], pt, inp[f"interp_idx.{lvl}"])
            rgb, pt, rgbd = self.up_fusion[j](rgb0, dec, inp[f"r2p_up.{j}"], inp[f"p2r_up.{j}"])
            if c["short_skips"]:
                rgbd = self.up_short[j](rgbd, nearest_interpolation(rgbd_prev, inp[f"interp_idx.{lvl}"]))
            if c["long_skips"]:
                rgbd = self.up_long[j](rgbd, rgbd_ds[2 - j])
            rgbd_prev = rgbd
        rgb_full = self.cnn.up_stage(3, rgb)
        assert rgb_full.shape[2] == H and rgb_full.shape[3] == W, "image size must be a multiple of 8"
        pt_full = self.rndla.up_stage(3, pt_enc0, pt, inp["interp_idx.0"])
        rgb_at_pts = gather_points(rgb_full.reshape(B, rgb_full.shape[1], H * W), inp["choose"])
        rgbd = F.mish(self.final_bn(self.final_conv(torch.cat([pt_full, rgb_at_pts], 1))))
        if c["short_skips"]:
            rgbd = self.final_short(rgbd, nearest_interpolation(rgbd_prev, inp["interp_idx.0"]))
        out = {"rgbd": rgbd, "seg_logits": self.seg_head(rgbd)}
        N = rgbd.shape[2]
        offsets = self.kp_head(rgbd).permute(0, 2, 1).reshape(B, N, K, 3)
        out["kp_offsets"] = offsets.permute(0, 2, 1, 3)
        xyz = inp["points"][:, :, 0:3]
        out["kp_votes"] = xyz.unsqueeze(2) - offsets
        out["kp_center"] = out["kp_votes"].mean(2)
        labels = inp["labels"]  # training: the ground-truth labels drive the pose branch
        model = self.model_keypoints[labels]  # (B, N, K, 3)
        kpg = self.kp_graph(out["kp_votes"], model)
        local = self.local_graph(torch.cat([rgbd, kpg], 1), inp["interp_idx.0"])
        pooled = segment_pool(local, labels, c["num_classes"], c["pool_background"])
        out["R"] = rotation_from_6d(self.rot_head(pooled).permute(0, 2, 1))
        out["t"] = out["kp_center"] + self.trans_head(pooled).permute(0, 2, 1)
        return out


# ---------------------------------------------------------------- losses (train/losses.cpp, train/pose_loss.cpp)
def focal_loss(logits, labels, gamma, detach_weight):
    lp = torch.gather(F.log_softmax(logits, 1), 1, labels.unsqueeze(1))
    weight = (1 - lp.exp()) ** gamma
    if detach_weight:
        weight = weight.detach()
    return -(weight * lp).mean()


def _fg(labels, dtype):
    mask = (labels > 0).to(dtype)
    inv = 1.0 / (mask.sum(1).double() + 1e-3)
    return mask, inv.to(dtype)


def keypoint_offset_loss(pred, target, labels):
    B, _, N, _ = pred.shape
    mask, inv = _fg(labels, pred.dtype)
    return ((pred - target).abs() * mask.view(B, 1, N, 1)).sum((1, 2, 3)).mul(inv).sum()


def keypoint_geometry_loss(pred, target, labels):
    B, K, N, _ = pred.shape
    flat = labels.reshape(-1)
    idx = torch.nonzero(flat > 0).squeeze(1)
    counts = (labels > 0).sum(1).double()
    w = (1.0 / (counts[idx // N] + 1e-3)).to(pred.dtype).unsqueeze(1)
    pf = pred.permute(0, 2, 1, 3).reshape(B * N, K, 3)[idx]
    tf = target.permute(0, 2, 1, 3).reshape(B * N, K, 3)[idx]
    I, J = torch.triu_indices(K, K, 1)
    dp, dt = pf[:, J] - pf[:, I], tf[:, J] - tf[:, I]
    denom = dp.norm(dim=2).clamp(min=1e-8) * dt.norm(dim=2).clamp(min=1e-8)
    return ((1 - (dp * dt).sum(2) / denom) * w).sum()


def translation_loss(pred, target, labels):
    B, N, _ = pred.shape
    mask, inv = _fg(labels, pred.dtype)
    return ((pred - target).abs() * mask.view(B, N, 1)).sum((1, 2)).mul(inv).sum()


def rotation_log(R):
    """(P, 3, 3) numpy float64 -> (P, 3) rotation vectors (rotation.cpp's rule, incl. near 0 and near pi)."""
    out = np.zeros((R.shape[0], 3))
    for i, r in enumerate(R.reshape(-1, 9)):
        cos_a = min(1.0, max(-1.0, (r[0] + r[4] + r[8] - 1.0) / 2.0))
        a = math.acos(cos_a)
        v = np.array([r[7] - r[5], r[2] - r[6], r[3] - r[1]])
        if a < 1e-6:
            out[i] = 0.5 * v
        elif math.pi - a < 1e-3:
            k = 0
            if r[4] > r[0]:
                k = 1
            if r[8] > r[k * 4]:
                k = 2
            d = math.sqrt(max(0.0, (r[k * 4] + 1.0) / 2.0))
            axis = np.array([d if j == k else (r[j * 3 + k] + r[k * 3 + j]) / (4.0 * d) for j in range(3)])
            sign = -1.0 if axis @ v < 0 else 1.0
            out[i] = sign * a * axis / np.linalg.norm(axis)
        else:
            out[i] = a / (2.0 * math.sin(a)) * v
    return out


def nearest_to_mean(v):
    d = ((v - v.mean(0)) ** 2).sum(1)
    return int(np.argmin(d))  # first minimum, as the C++ strict <


def pose_losses(out, inp, weights, symmetric_ids, given_selection=None):
    """The total and every term. given_selection: (O,) point indices the C++ chose (parity), else own selection.
    Returns (terms dict, own selection list)."""
    labels = inp["labels"]
    B, N = labels.shape
    dt = out["R"].dtype
    cls = inp["target.cls_ids"]
    R_sel, R_gt, pts, sym, own = [], [], [], [], []
    o = 0
    for b in range(B):
        for i in range(cls.shape[1]):
            c = int(cls[b, i])
            if c <= 0 or not bool((labels[b] == c).any()):
                continue
            members = torch.nonzero(labels[b] == c).squeeze(1)
            Rc = out["R"][b, members].detach().double().numpy()
            own.append(int(members[nearest_to_mean(rotation_log(Rc))]))
            idx = own[-1] if given_selection is None else int(given_selection[o])
            R_sel.append(out["R"][b, idx])
            R_gt.append(inp["target.RTs"][b, i, :, 0:3].to(dt))
            pts.append(inp[f"target.model_points.{c}"].to(dt))
            sym.append(c in symmetric_ids)
            o += 1
    terms = {"seg": focal_loss(out["seg_logits"], labels, weights["focal_gamma"], weights["focal_detach_weight"]),
             "kp": keypoint_offset_loss(out["kp_offsets"], inp["target.kp_offsets"].to(dt), labels),
             "geom": keypoint_geometry_loss(out["kp_offsets"], inp["target.kp_offsets"].to(dt), labels),
             "t": translation_loss(out["t"], inp["target.point_t"].to(dt), labels)}
    if not R_sel:
        terms["rot"] = out["R"].sum() * 0.0
    else:
        Rp, Rg, P = torch.stack(R_sel), torch.stack(R_gt), torch.stack(pts)
        a, g = P @ Rp.transpose(1, 2), P @ Rg.transpose(1, 2)
        add = (a - g).norm(dim=2).mean(1)
        adds = (g.unsqueeze(2) - a.unsqueeze(1)).norm(dim=3).min(2)[0].mean(1)
        s = torch.tensor(sym)
        terms["rot"] = (add[~s].sum() + adds[s].sum()) / len(sym)
    w = weights
    terms["total"] = (terms["seg"] * w["alpha"] + terms["kp"] * w["beta"] + terms["geom"] * w["gamma"] +
                      (terms["rot"] + terms["t"] * w["mu"]) * w["delta"])
    return terms, own


def is_no_decay_parameter(name, p):
    """train/adamw.h's default rule (biases, <= 1-D tensors, parameters of modules named bn*/norm*/...norm<digits>)."""
    import re
    parts = name.split(".")
    if parts[-1] == "bias" or p.dim() <= 1:
        return True
    for m in parts[:-1]:
        m = m.lower()
        if m.startswith("bn") or m.startswith("norm") or re.search(r"norm\d*$", m):
            return True
    return False
