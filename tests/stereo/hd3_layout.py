"""Parameter names and shapes of the published HD3 stereo model (ucbdrive/hd3, ``dlaup`` + ``hda``).

Written out from the published module definitions (``models/dla.py``, ``models/dla_up.py``,
``models/decoder.py``, ``models/hd3net.py``) for the checkpoint tests: the keys a
``DataParallel(HD3Model("stereo", "dlaup", "hda", [4] * 6))`` state dict holds, with their shapes.
"""

from __future__ import annotations

Shape = tuple[int, ...]

#: Published DLA-34 channels of levels 0..6 and tree depths.
CHANNELS = (16, 32, 64, 128, 256, 512, 512)
DEPTHS = (1, 1, 1, 2, 2, 1, 1)
#: IDA-up stages as the published DLAUp builds them: (output channels, input channels).
IDA_STAGES = (
    (512, (512, 512)),
    (256, (256, 512, 512)),
    (128, (128, 256, 256, 256)),
    (64, (64, 128, 128, 128, 128)),
    (32, (32, 64, 64, 64, 64, 64)),
)
#: Left-feature channels fed to Decoder_l for l = 1..5.
DECODER_FEATURES = (512, 256, 128, 64, 32)
BINS = 9
HIDDEN = 128


def _bn(out: dict[str, Shape], name: str, c: int) -> None:
    for leaf in ("weight", "bias", "running_mean", "running_var"):
        out[f"{name}.{leaf}"] = (c,)
    out[f"{name}.num_batches_tracked"] = ()


def _conv(out: dict[str, Shape], name: str, cout: int, cin: int, k: int, bias: bool = False) -> None:
    out[f"{name}.weight"] = (cout, cin, k, k)
    if bias:
        out[f"{name}.bias"] = (cout,)


def _basic_block(out: dict[str, Shape], name: str, cin: int, cout: int) -> None:
    _conv(out, f"{name}.conv1", cout, cin, 3)
    _bn(out, f"{name}.bn1", cout)
    _conv(out, f"{name}.conv2", cout, cout, 3)
    _bn(out, f"{name}.bn2", cout)


def _tree(out: dict[str, Shape], name: str, depth: int, cin: int, cout: int, level_root: bool,
          root_dim: int = 0) -> None:
    root_dim = (2 * cout if root_dim == 0 else root_dim) + (cin if level_root else 0)
    if depth == 1:
        _basic_block(out, f"{name}.tree1", cin, cout)
        _basic_block(out, f"{name}.tree2", cout, cout)
        _conv(out, f"{name}.root.conv", cout, root_dim, 1)
        _bn(out, f"{name}.root.bn", cout)
    else:
        _tree(out, f"{name}.tree1", depth - 1, cin, cout, False)
        _tree(out, f"{name}.tree2", depth - 1, cout, cout, False, root_dim + cout)
    if cin != cout:
        _conv(out, f"{name}.project.0", cout, cin, 1)
        _bn(out, f"{name}.project.1", cout)


def published_hd3_stereo_shapes(prefix: str = "module.hd3net.") -> dict[str, Shape]:
    """Every state-dict key of the published stereo model (no context module) and its shape."""
    out: dict[str, Shape] = {}
    base = "encoder.base"
    _conv(out, f"{base}.base_layer.0", CHANNELS[0], 3, 7)
    _bn(out, f"{base}.base_layer.1", CHANNELS[0])
    _conv(out, f"{base}.level0.0", CHANNELS[0], CHANNELS[0], 3)
    _bn(out, f"{base}.level0.1", CHANNELS[0])
    _conv(out, f"{base}.level1.0", CHANNELS[1], CHANNELS[0], 3)
    _bn(out, f"{base}.level1.1", CHANNELS[1])
    for lvl in range(2, 7):
        _tree(out, f"{base}.level{lvl}", DEPTHS[lvl], CHANNELS[lvl - 1], CHANNELS[lvl], level_root=lvl > 2)
    for i, (cout, cins) in enumerate(IDA_STAGES):
        name = f"encoder.dla_up.ida_{i}"
        for j, cin in enumerate(cins):
            if cin != cout:
                _conv(out, f"{name}.proj_{j}.0", cout, cin, 1)
                _bn(out, f"{name}.proj_{j}.1", cout)
            if j > 0:  # inputs coarser than the first are upsampled 2x by a depthwise deconv
                out[f"{name}.up_{j}.weight"] = (cout, 1, 4, 4)
        for j in range(1, len(cins)):
            _conv(out, f"{name}.node_{j}.0", cout, 2 * cout, 3)
            _bn(out, f"{name}.node_{j}.1", cout)
    for lvl in range(6):
        _bn(out, f"cost_bn_{lvl}", BINS)
        cin = BINS if lvl == 0 else BINS + DECODER_FEATURES[lvl - 1] + BINS + 1
        d = f"Decoder_{lvl}"
        _conv(out, f"{d}.mapping.block1.conv1", HIDDEN, cin, 3)
        _bn(out, f"{d}.mapping.block1.bn2", HIDDEN)
        _conv(out, f"{d}.mapping.block1.conv2", HIDDEN, HIDDEN, 3)
        _conv(out, f"{d}.mapping.block1.shortcut.0", HIDDEN, cin, 1)
        _bn(out, f"{d}.mapping.block2.bn1", HIDDEN)
        _conv(out, f"{d}.mapping.block2.conv1", HIDDEN, HIDDEN, 3)
        _bn(out, f"{d}.mapping.block2.bn2", HIDDEN)
        _conv(out, f"{d}.mapping.block2.conv2", HIDDEN, HIDDEN, 3)
        _bn(out, f"{d}.mapping.root.0", 2 * HIDDEN)
        _conv(out, f"{d}.mapping.root.2", HIDDEN, 2 * HIDDEN, 1)
        _bn(out, f"{d}.cls.0", HIDDEN)
        _conv(out, f"{d}.cls.2", BINS, HIDDEN, 1, bias=True)
        if lvl < 5:
            _bn(out, f"{d}.up.0", HIDDEN)
            out[f"{d}.up.2.weight"] = (HIDDEN, BINS, 4, 4)  # ConvTranspose2d: (in, out, k, k)
            _bn(out, f"{d}.up.3", BINS)
    return {prefix + k: v for k, v in out.items()}


def published_parameter_count() -> int:
    """Learnable parameters of the published model (BN running statistics excluded)."""
    stats = ("running_mean", "running_var", "num_batches_tracked")
    total = 0
    for key, shape in published_hd3_stereo_shapes().items():
        if not key.endswith(stats):
            n = 1
            for s in shape:
                n *= s
            total += n
    return total
