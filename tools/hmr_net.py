"""PyTorch reference architecture of SPIN's HMR regressor (run outside Blender; torchvision not needed).

ResNet-50 backbone written out here (torchvision is not used), average pool, then the iterative regressor:
3 iterations starting from the mean parameters (``smpl_mean_params.npz``: pose as 24 × 6-D, shape, camera),
each adding fc1 → fc2 → (decpose, decshape, deccam) corrections. The 6-D pose becomes 24 rotation matrices
by Gram-Schmidt. Parameter and buffer names mirror SPIN's ``model_checkpoint.pt['model']`` key for key.
"""

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

IMG_RES = 224
IMG_NORM_MEAN = (0.485, 0.456, 0.406)
IMG_NORM_STD = (0.229, 0.224, 0.225)
FOCAL_LENGTH = 5000.0  # SPIN's convention for turning the weak-perspective camera into a translation
NPOSE = 24 * 6


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, cin, planes, stride=1, downsample=None):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, planes, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(planes * 4)
        self.downsample = downsample

    def forward(self, x):
        out = F.relu(self.bn1(self.conv1(x)))
        out = F.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        skip = x if self.downsample is None else self.downsample(x)
        return F.relu(out + skip)


def _cross(a, b):
    # written out: the TorchScript ONNX exporter has no linalg_cross
    return torch.stack((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1],
                        a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                        a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), dim=1)


def rot6d_to_rotmat(x):
    """(B, 144) 6-D rotations (each read as a 3×2 matrix, column-wise) → (B·24, 3, 3)."""
    x = x.reshape(-1, 3, 2)
    a1, a2 = x[:, :, 0], x[:, :, 1]
    b1 = F.normalize(a1, dim=1)
    b2 = F.normalize(a2 - (b1 * a2).sum(1, keepdim=True) * b1, dim=1)
    b3 = _cross(b1, b2)
    return torch.stack((b1, b2, b3), dim=-1)


def mean_params_from_npz(path):
    """(pose (144,), shape (10,), cam (3,)) float32 from SPIN's smpl_mean_params.npz (no pickles allowed)."""
    with np.load(path, allow_pickle=False) as data:
        return (data["pose"].astype(np.float32), data["shape"].astype(np.float32), data["cam"].astype(np.float32))


def synthetic_mean_params(seed=0):
    """Mean parameters for tests: identity-ish 6-D rotations plus small noise, SPIN-like camera."""
    rng = np.random.default_rng(seed)
    pose = np.tile(np.array([1, 0, 0, 1, 0, 0], np.float32), 24) + 0.05 * rng.standard_normal(NPOSE).astype(np.float32)
    shape = 0.1 * rng.standard_normal(10).astype(np.float32)
    cam = np.array([0.9, 0.0, 0.2], np.float32)
    return pose, shape, cam


class HMR(nn.Module):
    def __init__(self, mean_params, layers=(3, 4, 6, 3)):
        super().__init__()
        self._cin = 64
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.layer1 = self._make_layer(64, layers[0])
        self.layer2 = self._make_layer(128, layers[1], stride=2)
        self.layer3 = self._make_layer(256, layers[2], stride=2)
        self.layer4 = self._make_layer(512, layers[3], stride=2)
        self.fc1 = nn.Linear(512 * 4 + NPOSE + 13, 1024)
        self.fc2 = nn.Linear(1024, 1024)
        self.decpose = nn.Linear(1024, NPOSE)
        self.decshape = nn.Linear(1024, 10)
        self.deccam = nn.Linear(1024, 3)
        pose, shape, cam = (torch.as_tensor(np.asarray(a, np.float32)).reshape(1, -1) for a in mean_params)
        self.register_buffer("init_pose", pose)
        self.register_buffer("init_shape", shape)
        self.register_buffer("init_cam", cam)

    def _make_layer(self, planes, blocks, stride=1):
        downsample = None
        if stride != 1 or self._cin != planes * 4:
            downsample = nn.Sequential(nn.Conv2d(self._cin, planes * 4, 1, stride=stride, bias=False),
                                       nn.BatchNorm2d(planes * 4))
        mods = [Bottleneck(self._cin, planes, stride, downsample)]
        self._cin = planes * 4
        mods += [Bottleneck(self._cin, planes) for _ in range(1, blocks)]
        return nn.Sequential(*mods)

    def forward(self, x, n_iter=3):
        b = x.shape[0]
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, stride=2, padding=1)
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        xf = F.avg_pool2d(x, 7, stride=1).reshape(b, -1)
        pose = self.init_pose.expand(b, -1)
        shape = self.init_shape.expand(b, -1)
        cam = self.init_cam.expand(b, -1)
        for _ in range(n_iter):  # dropout layers of training are identities at inference
            h = self.fc2(self.fc1(torch.cat([xf, pose, shape, cam], 1)))
            pose = self.decpose(h) + pose
            shape = self.decshape(h) + shape
            cam = self.deccam(h) + cam
        return rot6d_to_rotmat(pose).reshape(b, 24, 3, 3), shape, cam
