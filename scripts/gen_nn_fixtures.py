#!/usr/bin/python3
"""Reference fixtures for kg_nn_tests (tests/nn/), from Debian's python3-torch 1.13 + python3-torchvision.

Usage: /usr/bin/python3 scripts/gen_nn_fixtures.py [out_dir]   (default tests/fixtures)

Writes (all seeded; nothing is downloaded):
  nn_resnet34.safetensors  A torchvision ResNet34 built by torchvision's own ResNet/_make_layer/BasicBlock code at
                           base width 8 (1/8 of 64: the full model is 87 MB, too big to commit), randomly initialised
                           with random BatchNorm statistics, saved as .pth and converted by
                           scripts/convert_torchvision_resnet34.py. Holds the converted weights ("w.feats.*"), the
                           weights of a re-statement of FFB6D's PSP module / decoder ("w.psp.*", "w.up_1.*", ...),
                           an input "x" (2x3x64x96) and eval-mode outputs: torchvision strides ("tv_features"),
                           FFB6D strides ("ffb6d_features") and every stage of the RGB branch ("rgb_ds{i}", "rgb_up{i}");
                           then a training-mode forward + backward of the FFB6D-stride trunk ("train_*": features,
                           the gradients of the input and of GRAD_KEYS in f32 and, as the reference, in f64).
                           Metadata "full_resnet34_keys" lists key:shape of a full-width converted ResNet34.
  nn_randla.safetensors    FFB6D's RandLA-Net blocks re-stated below with FFB6D's module names: one dilated residual
                           block of the YCB config (8 -> 2x32) in eval mode ("blk_eval_out") and in training mode
                           with the gradients of sum(out * g) ("blk_train_*"); and the whole encoder-decoder with
                           d_out 8-16-32-64 on 2048 points with real k-NN tables, eval mode ("net_*").
"""
import collections
import copy
import os
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from convert_torchvision_resnet34 import convert, save_safetensors  # noqa: E402
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "reference"))
# FFB6D's PSP module and decoder stage, stated once for the fixtures and the KGpose reference.
from kgpose_torch_model import PspModule, PspUpsample  # noqa: E402

torch.set_num_threads(2)


def randomize_bn(model, gen):
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm):
            n = m.num_features
            with torch.no_grad():
                m.weight.copy_(torch.rand(n, generator=gen) + 0.5)
                m.bias.copy_(torch.randn(n, generator=gen) * 0.1)
                m.running_mean.copy_(torch.randn(n, generator=gen) * 0.1)
                m.running_var.copy_(torch.rand(n, generator=gen) + 0.5)
                m.num_batches_tracked.fill_(int(torch.randint(1, 100, (1,), generator=gen)))


# ----------------------------------------------------------------------------------------------- RGB branch
def small_torchvision_resnet34(w):
    from torchvision.models.resnet import BasicBlock
    m = torchvision.models.resnet34()
    m.inplanes = w
    m.conv1 = nn.Conv2d(3, w, kernel_size=7, stride=2, padding=3, bias=False)
    m.bn1 = nn.BatchNorm2d(w)
    m.layer1 = m._make_layer(BasicBlock, w, 3)
    m.layer2 = m._make_layer(BasicBlock, 2 * w, 4, stride=2)
    m.layer3 = m._make_layer(BasicBlock, 4 * w, 6, stride=2)
    m.layer4 = m._make_layer(BasicBlock, 8 * w, 3, stride=2)
    m.fc = nn.Linear(8 * w, 1000)
    return m


def resnet_trunk(m, x):
    x = m.maxpool(m.relu(m.bn1(m.conv1(x))))
    return m.layer4(m.layer3(m.layer2(m.layer1(x))))


def ffb6d_strides(m):
    """FFB6D's extractor: layer3 and layer4 keep stride 1 (no dilation), output stride 8."""
    for layer in (m.layer3, m.layer4):
        layer[0].conv1.stride = (1, 1)
        layer[0].downsample[0].stride = (1, 1)


class RgbBranchRef(nn.Module):
    def __init__(self, feats, m):
        super().__init__()
        c = lambda n: int(round(n * m))  # noqa: E731
        self.feats = feats
        self.psp = PspModule(c(512), c(1024))
        self.drop_1 = nn.Dropout2d(0.3)
        self.up_1, self.up_2, self.up_3 = PspUpsample(c(1024), c(256)), PspUpsample(c(256), c(64)), PspUpsample(c(64), c(64))
        self.drop_2 = nn.Dropout2d(0.15)
        self.final = nn.Sequential(nn.Conv2d(c(64), c(64), 1), nn.LogSoftmax(dim=1))

    def forward(self, x):  # FFB6D's stage order (ffb6d.py cnn_*_stages), without fusion
        f = self.feats
        y = f.maxpool(f.relu(f.bn1(f.conv1(x))))
        ds = [f.layer1(y)]
        ds.append(f.layer2(ds[-1]))
        ds.append(f.layer4(f.layer3(ds[-1])))
        ds.append(self.drop_1(self.psp(ds[-1])))
        up = [self.drop_2(self.up_1(ds[-1]))]
        up.append(self.drop_2(self.up_2(up[-1])))
        up.append(self.final(up[-1]))
        up.append(self.final(self.up_3(up[-1])))
        return ds, up


# Parameters whose training-mode gradients the fixture keeps (all of them would double the file).
GRAD_KEYS = ("conv1.weight", "bn1.weight", "layer1.0.conv1.weight", "layer2.0.downsample.0.weight",
             "layer3.5.bn2.bias", "layer4.0.conv1.weight", "layer4.2.conv2.weight", "layer4.2.bn2.weight")


def gen_resnet(out_dir, tmp_dir):
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1)
    width, mult = 8, 8 / 64
    tv = small_torchvision_resnet34(width)
    randomize_bn(tv, gen)
    pth = os.path.join(tmp_dir, "resnet34_w8.pth")
    torch.save(tv.state_dict(), pth)
    conv = convert(torch.load(pth, map_location="cpu"))  # the converter's code path on a real .pth

    x = torch.randn(2, 3, 64, 96, generator=gen)
    tv.eval()
    with torch.no_grad():
        tv_feat = resnet_trunk(tv, x)
        ffb6d_strides(tv)
        ffb_feat = resnet_trunk(tv, x)
        branch = RgbBranchRef(tv, mult)
        randomize_bn(branch.up_1, gen)
        randomize_bn(branch.up_2, gen)
        randomize_bn(branch.up_3, gen)
        for p in (branch.up_1.conv[3].weight, branch.up_2.conv[3].weight, branch.up_3.conv[3].weight):
            p.copy_(torch.rand(1, generator=gen) * 0.5)
        branch.eval()
        ds, up = branch(x)

    out = collections.OrderedDict()
    for k, v in conv.items():
        out["w.feats." + k] = v
    for k, v in branch.state_dict().items():
        if not k.startswith("feats."):
            out["w." + k] = v
    out["x"] = x
    out["tv_features"] = tv_feat
    out["ffb6d_features"] = ffb_feat
    for i, t in enumerate(ds):
        out["rgb_ds%d" % i] = t
    for i, t in enumerate(up):
        out["rgb_up%d" % i] = t

    # Training mode (batch-stat BatchNorm) forward + backward of sum(features * g) through the FFB6D-stride trunk.
    # Batch-stat BatchNorm on small maps is ill-conditioned: torch's own f32 gradients of the first layers differ
    # from the f64 ones by ~1%, so the f64 gradients ("train_grad64*") are the reference and torch's f32 ones
    # ("train_grad32*") give the error an f32 implementation is allowed.
    tv64 = copy.deepcopy(tv).double()
    tv.train()
    tv64.train()
    xg = x.clone().requires_grad_(True)
    y = resnet_trunk(tv, xg)
    g = torch.randn(y.shape, generator=gen)
    (y * g).sum().backward()
    xg64 = x.double().requires_grad_(True)
    (resnet_trunk(tv64, xg64) * g.double()).sum().backward()
    out["train_g"], out["train_features"] = g, y.detach()
    out["train_grad32_x"], out["train_grad64_x"] = xg.grad, xg64.grad
    params, params64 = dict(tv.named_parameters()), dict(tv64.named_parameters())
    for k in GRAD_KEYS:
        out["train_grad32." + k] = params[k].grad
        out["train_grad64." + k] = params64[k].grad

    full = convert(torchvision.models.resnet34().state_dict())
    keys = ";".join("%s:%s" % (k, ",".join(str(s) for s in v.shape)) for k, v in full.items())
    save_safetensors(os.path.join(out_dir, "nn_resnet34.safetensors"), out,
                     {"script": "scripts/gen_nn_fixtures.py", "seed": "0/1", "torch": torch.__version__,
                      "torchvision": torchvision.__version__, "base_width": str(width),
                      "full_resnet34_keys": keys})


# ------------------------------------------------------------------------------------------- RandLA-Net
class _BNBase(nn.Sequential):  # re-statement of FFB6D models/RandLA/pytorch_utils.py (kernel 1 only)
    def __init__(self, n, bn):
        super().__init__()
        self.add_module("bn", bn(n, eps=1e-6, momentum=0.99))


class SharedMlp(nn.Sequential):
    def __init__(self, cin, cout, bn=True, activation=True, conv1d=False):
        super().__init__()
        conv = (nn.Conv1d if conv1d else nn.Conv2d)(cin, cout, 1, bias=not bn)
        nn.init.kaiming_normal_(conv.weight)
        if not bn:
            nn.init.constant_(conv.bias, 0)
        self.add_module("conv", conv)
        if bn:
            self.add_module("bn", _BNBase(cout, nn.BatchNorm1d if conv1d else nn.BatchNorm2d))
        if activation:
            self.add_module("activation", nn.LeakyReLU(0.2))


def gather_neighbour(pc, idx):  # pc: B x N x d, idx: B x M x K -> B x M x K x d
    b, m, k = idx.shape
    g = torch.gather(pc, 1, idx.reshape(b, -1).unsqueeze(-1).repeat(1, 1, pc.shape[2]))
    return g.reshape(b, m, k, pc.shape[2])


class Att_pooling(nn.Module):
    def __init__(self, d_in, d_out):
        super().__init__()
        self.fc = nn.Conv2d(d_in, d_in, (1, 1), bias=False)
        self.mlp = SharedMlp(d_in, d_out)

    def forward(self, f):
        s = F.softmax(self.fc(f), dim=3)
        return self.mlp(torch.sum(f * s, dim=3, keepdim=True))


class Building_block(nn.Module):
    def __init__(self, d_out):
        super().__init__()
        self.mlp1 = SharedMlp(10, d_out // 2)
        self.att_pooling_1 = Att_pooling(d_out, d_out // 2)
        self.mlp2 = SharedMlp(d_out // 2, d_out // 2)
        self.att_pooling_2 = Att_pooling(d_out, d_out)

    def forward(self, xyz, feature, idx):
        nxyz = gather_neighbour(xyz, idx)
        tile = xyz.unsqueeze(2).repeat(1, 1, idx.shape[-1], 1)
        rel = tile - nxyz
        dis = torch.sqrt(torch.sum(rel ** 2, dim=-1, keepdim=True))
        f_xyz = self.mlp1(torch.cat([dis, rel, tile, nxyz], dim=-1).permute(0, 3, 1, 2))
        f_nb = gather_neighbour(feature.squeeze(-1).permute(0, 2, 1), idx).permute(0, 3, 1, 2)
        f_agg = self.att_pooling_1(torch.cat([f_nb, f_xyz], dim=1))
        f_xyz = self.mlp2(f_xyz)
        f_nb = gather_neighbour(f_agg.squeeze(-1).permute(0, 2, 1), idx).permute(0, 3, 1, 2)
        return self.att_pooling_2(torch.cat([f_nb, f_xyz], dim=1))


class Dilated_res_block(nn.Module):
    def __init__(self, d_in, d_out):
        super().__init__()
        self.mlp1 = SharedMlp(d_in, d_out // 2)
        self.lfa = Building_block(d_out)
        self.mlp2 = SharedMlp(d_out, d_out * 2, activation=False)
        self.shortcut = SharedMlp(d_in, d_out * 2, activation=False)

    def forward(self, feature, xyz, idx):
        f = self.mlp2(self.lfa(xyz, self.mlp1(feature), idx))
        return F.leaky_relu(f + self.shortcut(feature), negative_slope=0.2)


class RandlaRef(nn.Module):  # FFB6D's use of RandLA-Net: fc0, encoder, decoder blocks (no decoder_0 / fc1-3)
    def __init__(self, d_out, in_c=9):
        super().__init__()
        self.fc0 = SharedMlp(in_c, 8, conv1d=True)
        self.dilated_res_blocks = nn.ModuleList()
        d_in = 8
        for d in d_out:
            self.dilated_res_blocks.append(Dilated_res_block(d_in, d))
            d_in = 2 * d
        self.decoder_blocks = nn.ModuleList()
        dd, L = d_in, len(d_out)
        for j in range(L):
            if j < L - 1:
                cin, cout = dd + 2 * d_out[-j - 2], 2 * d_out[-j - 2]
            else:
                cin, cout = 4 * d_out[0], 2 * d_out[0]
            self.decoder_blocks.append(SharedMlp(cin, cout))
            dd = cout

    def forward(self, feats, xyz, neigh, sub, interp):
        f = self.fc0(feats).unsqueeze(3)
        enc = []
        for i, blk in enumerate(self.dilated_res_blocks):
            e = blk(f, xyz[i], neigh[i])
            b, d = e.shape[0], e.shape[1]
            s = torch.gather(e.squeeze(3), 2, sub[i].reshape(b, -1).unsqueeze(1).repeat(1, d, 1))
            f = s.reshape(b, d, -1, sub[i].shape[-1]).max(dim=3, keepdim=True)[0]
            if i == 0:
                enc.append(e)
            enc.append(f)
        dec = []
        for j, blk in enumerate(self.decoder_blocks):
            ii = interp[-j - 1]
            up = torch.gather(f.squeeze(3), 2, ii.reshape(ii.shape[0], -1).unsqueeze(1).repeat(1, f.shape[1], 1))
            f = blk(torch.cat([enc[-j - 2], up.unsqueeze(3)], dim=1))
            dec.append(f)
        return enc, dec


def knn(query, ref, k):  # query: M x 3, ref: N x 3 -> M x k indices into ref
    return torch.cdist(query, ref).topk(k, dim=1, largest=False).indices


def gen_randla(out_dir):
    torch.manual_seed(2)
    gen = torch.Generator().manual_seed(3)
    out = collections.OrderedDict()

    # One dilated residual block of the YCB config (layer 0: 8 -> 2 x 32), B = 2, N = 64, K = 16.
    blk = Dilated_res_block(8, 32)
    randomize_bn(blk, gen)
    B, N, K = 2, 64, 16
    feat = torch.randn(B, 8, N, 1, generator=gen)
    xyz = torch.rand(B, N, 3, generator=gen) * 0.2
    idx = torch.stack([knn(xyz[b], xyz[b], K) for b in range(B)])
    for k, v in blk.state_dict().items():
        out["blk_w." + k] = v.clone()  # state_dict shares storage: training below updates the stats in place
    out["blk_feature"], out["blk_xyz"], out["blk_neigh_idx"] = feat.squeeze(3), xyz, idx
    blk.eval()
    with torch.no_grad():
        out["blk_eval_out"] = blk(feat, xyz, idx).squeeze(3)
    blk.train()
    f = feat.clone().requires_grad_(True)
    y = blk(f, xyz, idx)
    g = torch.randn(y.shape, generator=gen)
    (y * g).sum().backward()
    out["blk_train_out"], out["blk_train_g"] = y.detach().squeeze(3), g.squeeze(3)
    out["blk_train_grad_feature"] = f.grad.squeeze(3)
    for k, p in blk.named_parameters():
        out["blk_train_grad." + k] = p.grad
    for k, v in blk.state_dict().items():
        if "running" in k or "num_batches" in k:
            out["blk_train_after." + k] = v.clone()

    # The whole encoder-decoder at reduced width on a 2048-point pyramid with real k-NN tables.
    d_out = [8, 16, 32, 64]
    net = RandlaRef(d_out)
    randomize_bn(net, gen)
    net.eval()
    n0 = 2048
    pts = torch.rand(n0, 3, generator=gen) * 0.3
    xyz_l, neigh_l, sub_l, interp_l = [], [], [], []
    cur = pts
    for i in range(4):
        nxt = cur[: cur.shape[0] // 4]
        nb = knn(cur, cur, 16)
        xyz_l.append(cur.unsqueeze(0))
        neigh_l.append(nb.unsqueeze(0))
        sub_l.append(nb[: nxt.shape[0]].unsqueeze(0))
        interp_l.append(knn(cur, nxt, 1).unsqueeze(0))
        cur = nxt
    feats = torch.randn(1, 9, n0, generator=gen)
    with torch.no_grad():
        enc, dec = net(feats, xyz_l, neigh_l, sub_l, interp_l)
    for k, v in net.state_dict().items():
        out["net_w." + k] = v.clone()
    out["net_features"] = feats
    for i in range(4):
        out["net_xyz%d" % i], out["net_neigh%d" % i] = xyz_l[i], neigh_l[i]
        out["net_sub%d" % i], out["net_interp%d" % i] = sub_l[i], interp_l[i]
    for i, t in enumerate(enc):
        out["net_enclist%d" % i] = t.squeeze(3)
    for j, t in enumerate(dec):
        out["net_dec%d" % j] = t.squeeze(3)
    save_safetensors(os.path.join(out_dir, "nn_randla.safetensors"), out,
                     {"script": "scripts/gen_nn_fixtures.py", "seed": "2/3", "torch": torch.__version__})


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    out_dir = sys.argv[1] if len(sys.argv) > 1 else os.path.join(here, "..", "tests", "fixtures")
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        gen_resnet(out_dir, tmp)
    gen_randla(out_dir)
    for f in ("nn_resnet34.safetensors", "nn_randla.safetensors"):
        p = os.path.join(out_dir, f)
        print("%s: %.2f MB" % (p, os.path.getsize(p) / 1e6))


if __name__ == "__main__":
    main()
