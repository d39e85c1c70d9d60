"""Typed configuration of the perception bake stages (ResNet-18 features, detections, GloVe).

Three presets mirror the bake presets: ``smoke`` (seconds, tests), ``quick`` (a few minutes on 2
CPU cores) and ``paper`` (a GPU; the lineage's sizes). Every field can be overridden after
``PerceptionConfig.preset(name)`` returns.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

PresetName = Literal["smoke", "quick", "paper"]


DEFAULT_SCORE_THRESHOLD = 0.1
"""The export's single threshold when none was chosen on val (the softmax DETR's usual 0.1)."""


@dataclass
class DetrTrainConfig:
    """Size and optimisation of the DETR-family detector (``transformers``' DETR or RT-DETR)."""

    arch: Literal["detr", "rt_detr", "centernet", "centernet_detr"] = "detr"
    """``detr``: ``DetrForObjectDetection`` (the paper's; Hungarian loss with a softmax no-object
    class). ``rt_detr``: ``RTDetrForObjectDetection`` (Zhao et al. 2024), the DETR family's
    fast-converging member: multi-scale ResNet-18 features (strides 8/16/32), queries initialised
    from the top-scoring encoder tokens, denoising queries and a varifocal (sigmoid) loss. It
    reads pixels only. ``centernet``: NOT a DETR: a dense CenterNet-style detector (per-class
    centre heatmap, size and offset at stride 8 on a ResNet-18 trained from random weights;
    :mod:`cogrnav.perception.centernet`), the best detector on 2 CPU cores. Its schedule uses
    ``steps``, ``batch_size``, ``lr``, ``warmup_steps``, ``image_size``, ``train_bf16``, ``flip``
    and the training-room fields; the transformer fields do not apply. ``centernet_detr``: a
    two-stage DETR on that dense stage (Efficient-DETR-style): the same trunk and heads, plus a
    DETR decoder (``decoder_layers``, ``attention_heads``, ``ffn_dim``) over the
    ``num_queries`` highest heatmap peaks, trained with DETR's one-to-one set loss; its
    detections are the decoder's set predictions. ``lr`` is the decoder's, ``lr_backbone`` the
    trunk's and dense heads'."""

    num_queries: int = 100
    """Object queries per image (DETR's N). The lineage's 22cls export keeps one query per class."""
    d_model: int = 256
    """Transformer width; the paper's d = 256 is also the width of the exported decoder feature."""
    encoder_layers: int = 6
    """Transformer encoder layers (DETR-R50 uses 6)."""
    decoder_layers: int = 6
    """Transformer decoder layers (DETR-R50 uses 6)."""
    ffn_dim: int = 2048
    """Feed-forward width of every encoder/decoder layer."""
    attention_heads: int = 8
    """Attention heads per layer."""
    encoder_hidden_dim: int = 256
    """``rt_detr``: width of the hybrid encoder (AIFI + CCFM) over the three feature levels."""
    hidden_expansion: float = 1.0
    """``rt_detr``: channel expansion of the encoder's CSP fusion blocks (RT-DETR-R18 uses 0.5)."""
    num_denoising: int = 100
    """``rt_detr``: denoising queries per image (noised gt boxes and labels; 0 = off)."""
    freeze_backbone_bn: bool = True
    """``rt_detr``: replace the backbone's batch norms by frozen ones (RT-DETR's default for an
    ImageNet backbone). False = train them, for a backbone that still has to learn.
    transformers' DETR always freezes them."""
    levels: tuple[int, ...] = (2, 3, 4)
    """``rt_detr``: the ResNet-18 stages whose outputs feed the hybrid encoder (stage ``s`` has
    stride ``2 ** (s + 1)``: 1 = stride 4, 56 x 56 at 224 px; 4 = stride 32). RT-DETR uses
    (2, 3, 4). Adding stage 1 gives the deformable decoder and the query selection a stride-4 map
    for objects a few pixels wide; AIFI (the attention layer) always runs on the last level."""
    frozen_stages: int = 0
    """``rt_detr``: how many ResNet-18 stages (after the stem) stay frozen and are computed once
    per training view instead of every step. 0 = the whole backbone trains (RT-DETR as
    published). 2, 3 or 4: the stem and stages 1..k keep the dataset's ResNet-18 weights and run
    in eval mode; their stride-8 (and, for k >= 3, stride-16/32) outputs are cached in memory in
    float16 (about 200 KB a view for k = 2, twice that with ``flip``: each view is cached as seen
    and mirrored), so a step runs only stages k+1..4, the encoder and the decoder. The saved
    model is a plain RT-DETR whose frozen stages hold the initial weights, so it detects on
    pixels exactly as it trained."""
    dense_aux: float = 0.0
    """``rt_detr``: weight of a training-only one-to-many loss on *every* encoder token's class
    and box (``cogrnav.perception.dense``: FCOS-style assignment with centre sampling, RT-DETR's
    varifocal + L1 + GIoU), added to RT-DETR's one-to-one loss -- the hybrid assignment of
    H-DETR / Co-DETR, which speeds up DETR training. Inference and the saved model are plain
    RT-DETR. 0 = off (RT-DETR as published)."""
    zoom: float = 0.0
    """``inputs='pixels'``: random zoom-in crops during training. With probability 0.5 a
    training view is cropped to a square window whose side is a uniform fraction in
    ``[1 - zoom, 1]`` of the image's, at a uniform position, and resized back to
    ``image_size`` (so objects grow by up to ``1 / (1 - zoom)``). Boxes are clipped to the
    window; a box is kept if its pixel count times the kept fraction of its area is still
    >= the dataset's ``visibility_min_pixels`` (the rule that made it a gt box). 0 = off."""
    rooms_per_type: int = 0
    """Train on more rooms than the dataset holds: its training scenes plus the first N training
    rooms of each room type of the lineage split (the apartments count as one type), each as
    ``room_views`` random views rendered by the embedded world into ``ROOT/detector_rooms``
    (``cogrnav.perception.rooms``; val and test rooms are never used). 0 = every view of the
    dataset's own training scenes (as before). Needs a dataset of the embedded world."""
    room_views: int = 200
    """With ``rooms_per_type`` > 0: random views rendered per detector room (so the training
    set is about rooms x room_views views; 80 rooms x 200 = 16,000, the size of ``quick``'s
    own 8 rooms)."""
    centers_steps: int = 0
    """``inputs='pixels'``: before the detector trains, pretrain its ResNet-18 backbone from
    random weights for this many steps on dense object centres in the detector's own training
    views (``cogrnav.perception.centers``: a CenterNet heatmap per category at stride 8 and the
    box size, batch ``batch_size`` at ``image_size``, AdamW lr ``centers_lr``, bf16 per
    ``train_bf16``), and start the detector from it instead of the dataset's ResNet-18. The
    dataset's ResNet-18 (the agent's visual features) is not changed. The time counts in the
    detector's training time. 0 = off."""
    centers_lr: float = 1e-3
    """With ``centers_steps`` > 0: peak learning rate of the centre pretraining (100 warm-up
    steps, then cosine to 10 %)."""
    train_bf16: bool = False
    """bfloat16 autocast during training where the device supports it (see
    ``PerceptionConfig.bf16``; about 2x faster on AMX CPUs); weights stay float32."""
    dropout: float = 0.1
    """Transformer dropout (DETR's 0.1; 0 converges faster in short schedules on small data)."""
    inputs: Literal["pixels", "resnet18_maps"] = "pixels"
    """What the transformer reads. ``pixels``: the image through DETR's own ResNet-18 backbone,
    fine-tuned at ``lr_backbone`` (DETR as published). ``resnet18_maps``: the dataset's stored
    ResNet-18 layer4 maps (``resnet18_featuremap.hdf5``, 7 x 7 at 224 px), i.e. a frozen backbone
    shared with the agent's visual input. Training then never runs a backbone, which is what
    makes a CPU schedule long enough for DETR to learn (the ``quick`` preset). Training holds
    every training view's map in memory (~50 KB a view, e.g. 0.8 GB for ``quick``). The saved
    model's own backbone holds the same weights, so it also runs on pixels (e.g. on a robot)."""
    image_size: int = 300
    """Square input size the detector sees (images are resized; boxes are predicted normalised).
    With ``inputs = "resnet18_maps"`` this is 224, the maps' input size."""
    steps: int = 20000
    """Optimiser steps."""
    batch_size: int = 16
    """Images per step."""
    lr: float = 1e-4
    """AdamW learning rate of the transformer and heads (DETR's 1e-4)."""
    lr_backbone: float = 1e-5
    """AdamW learning rate of the ResNet backbone (DETR's 1e-5)."""
    weight_decay: float = 1e-4
    """AdamW weight decay (DETR's 1e-4)."""
    grad_clip: float = 0.1
    """Max gradient norm (DETR's 0.1)."""
    warmup_steps: int = 0
    """Linear learning-rate warm-up steps (0 = none)."""
    eos_coefficient: float = 0.1
    """Weight of the no-object class in the classification loss (DETR's 0.1)."""
    init_from: Path | None = None
    """A local folder with a pretrained transformers detector (``save_pretrained`` layout, e.g.
    ``facebook/detr-resnet-50`` fetched on a machine with internet; its timm backbone needs
    ``pip install timm``). Training then fine-tunes that model with a new 22-class head; its
    architecture (backbone, sizes, queries) comes from the folder and the size fields above are
    ignored. None = build the model from this config."""
    init_backbone: bool = True
    """Initialise the DETR backbone from the dataset's ResNet-18 weights (user ImageNet file or the
    self-pretrained one), as DETR starts from an ImageNet backbone. False = random backbone."""
    flip: bool = True
    """Random horizontal flips during training (boxes flipped with the image); pixels only."""
    channels_last: bool = False
    """``centernet`` / ``centernet_detr``: train the trunk and heads on channels-last tensors
    (the step 0.83x as long with bf16 on the 2-core AMD VM,
    ``benchmarks/bench_centernet_step.py``; float rounding differs, so a detector trained with
    it is not the one trained without). The other families always run channels-last
    (``cogrnav.perception.detr.fast_layout``)."""
    score_threshold: float | None = None
    """Export: a class's best query is written only if its class probability is at least this,
    for every class. None = the per-class thresholds chosen on val after training
    (:mod:`cogrnav.perception.slots`), or :data:`DEFAULT_SCORE_THRESHOLD` where none could be
    chosen (no val split, or no true positive there)."""
    eval_splits: tuple[str, ...] = ("val", "test")
    """Held-out splits evaluated (mAP@0.5 per category) after training inside ``bake``."""
    choose_thresholds: bool = True
    """After training, choose the export's per-class thresholds on val (one forward pass over
    the val views; see ``score_threshold``). False = save the detector without them; a later
    ``bake`` that reuses it, or ``cogrnav detector calibrate``, chooses them then."""
    log_every: int = 50
    """Print the training loss every this many steps (0 = never)."""

    @property
    def picks_thresholds(self) -> bool:
        """Whether the export's per-class thresholds are chosen on val (no explicit
        ``score_threshold``, and ``choose_thresholds``)."""
        return self.score_threshold is None and self.choose_thresholds

    curve_every: int = 0
    """Every this many steps, measure mAP@0.5 on ``curve_views`` views of the val split and add it
    to the provenance's ``map_curve`` (0 = never; costs inference time)."""
    curve_views: int = 400
    """Val views (evenly spaced, fixed) of each ``curve_every`` measurement."""


@dataclass
class PerceptionConfig:
    """Everything the ``resnet18`` and ``detr`` bake stages need."""

    resnet_weights: Path | None = None
    """A torchvision ResNet-18 state dict (e.g. ImageNet ``resnet18-f37072fd.pth``), loaded with
    strict key matching. None = pretrain the backbone on the baked training scenes instead."""
    pretrain_steps: int = 2000
    """Self-pretraining steps (multi-label object presence, BCE) when no weights file is given.
    Must be >= 1 then: features from random weights are never produced silently."""
    pretrain_batch: int = 32
    """Images per self-pretraining step."""
    pretrain_lr: float = 1e-3
    """Adam learning rate of the self-pretraining."""
    pretrain_image_size: int = 224
    """Input size during self-pretraining (smaller is faster on CPU; features are always 224)."""
    pretrain_task: Literal["presence", "presence+grid", "centers"] = "presence"
    """Self-pretraining target. ``presence``: which categories are in the image (BCE on ``fc``).
    ``presence+grid``: that plus, per cell of the layer4 grid, which categories' gt boxes overlap
    the cell (a 1x1-conv head on layer4, BCE; the head is not saved, the weights file keeps
    torchvision's layout). A denser, still free, supervision of the same boxes.
    ``centers``: dense object centres at stride 8 (a CenterNet heatmap per category and the box
    size, from a top-down neck over layer2-4 that is not saved; AdamW with warm-up and cosine,
    bf16 autocast per ``bf16``; ``cogrnav.perception.centers``): it supervises *where* objects
    are in the stages RT-DETR reads."""
    detector: Literal["oracle", "detr"] = "oracle"
    """``oracle``: boxes/labels from the id buffer, labelled ``oracle-detection``; ``detr``: a
    DETR trained on the training scenes' images."""
    detr: DetrTrainConfig = field(default_factory=DetrTrainConfig)
    """DETR size and training schedule (used when detector == "detr")."""
    device: Literal["auto", "cpu", "cuda"] = "cpu"
    """Where the networks run. ``cuda`` fails with a clear error when no GPU is visible."""
    batch_size: int = 32
    """Views per forward pass when extracting features / detections."""
    bf16: Literal["auto", "on", "off"] = "auto"
    """bfloat16 autocast for feature extraction: auto = on CUDA and on CPUs with AMX/AVX512-BF16
    (about 4x faster there), off = float32 everywhere (bit-reproducible across machines)."""
    glove_dim: int = 50
    """GloVe width (the paper uses 300; the bundled package has 50; others need ``glove_path``)."""
    glove_path: Path | None = None
    """A GloVe text file (e.g. glove.6B.300d.txt) for glove_dim != 50."""
    seed: int = 0
    """Seed of every random choice (sampling, initialisation, flips): same seed, same weights."""
    progress: bool = True
    """Per-scene progress bars (tqdm)."""
    torch_threads: int = 0
    """torch intra-op threads for these stages (0 = torch's default, one per core). On a machine
    shared with other jobs, 1 is often several times faster than 2 spinning OpenMP threads."""
    parallel: bool = False
    """Let the bake run scenes of these stages in worker processes (each re-loads the weights);
    False = one process using torch's intra-op threads (better on a GPU or a few cores)."""
    features: Literal["resnet18", "detector"] = "resnet18"
    """Where the agent's per-view ResNet-18 maps come from. ``resnet18``: the ``resnet18``
    stage's own backbone (a user file or the self-pretraining), one pass over every view, and
    the detector another. ``detector``: the trunk of the learned dense detector
    (``detector = "detr"`` with ``detr.arch`` ``centernet`` or ``centernet_detr``), which is a
    ResNet-18 trained on the detector rooms' boxes; its training moves into the ``resnet18``
    stage, and ONE forward pass over every view writes both files (the val/test mAP and the
    export thresholds come from that pass too). ``weights/resnet18.pt`` is then that trunk, so
    the robot runtime computes the same features (:mod:`cogrnav.perception.onepass`)."""
    fuse_oracle: bool = True
    """With ``detector = "oracle"``: the ``resnet18`` stage also writes the oracle detection
    file from the same ResNet-18 pass (the oracle's box features are that pass's layer3), and
    the ``detr`` stage then only checks it. False = the ``detr`` stage runs ResNet-18 again.
    The files are identical either way (tested)."""

    def check_features(self) -> None:
        """ValueError naming the fix when ``features = "detector"`` cannot be honoured."""
        if self.features == "resnet18":
            return
        if self.features != "detector":
            raise ValueError(f"features must be 'resnet18' or 'detector', not {self.features!r}")
        if self.detector != "detr" or self.detr.arch not in DENSE_ARCHS:
            raise ValueError(
                "features='detector' takes the agent's features from the learned dense "
                f"detector's trunk: it needs detector='detr' with arch in {DENSE_ARCHS} "
                f"(have detector={self.detector!r}, arch={self.detr.arch!r}; "
                "`--detector detr --detector-arch centernet`)"
            )
        if self.resnet_weights is not None:
            raise ValueError(
                "features='detector' replaces the ResNet-18 by the detector's trunk, so a "
                f"resnet_weights file ({self.resnet_weights}) would be ignored: drop one of them"
            )

    def use_bf16(self, device: Any) -> bool:
        """Whether feature extraction runs in bfloat16 on ``device`` (see ``bf16``)."""
        from cogrnav.perception.resnet import bf16_supported

        return self.bf16 == "on" or (self.bf16 == "auto" and bf16_supported(device))

    @classmethod
    def preset(cls, name: str) -> PerceptionConfig:
        """A fresh config for a named preset (``smoke``, ``quick``, ``paper``)."""
        if name not in PRESETS:
            raise ValueError(f"unknown perception preset {name!r}; choose one of {sorted(PRESETS)}")
        return dataclasses.replace(PRESETS[name], detr=dataclasses.replace(PRESETS[name].detr))

    def with_arch(self, preset: str, arch: str) -> None:
        """Switch ``detr`` to ``preset``'s schedule for ``arch`` (``DETR_PRESETS``), in place."""
        if self.detr.arch == arch:
            return
        key = (preset, arch)
        if key not in DETR_PRESETS:
            have = sorted(f"{p}/{a}" for p, a in DETR_PRESETS)
            raise ValueError(f"no {arch!r} detector schedule for preset {preset!r}; have {have}")
        self.detr = dataclasses.replace(DETR_PRESETS[key])


# A DETR small enough to learn in minutes on 2 CPU cores: it reads the dataset's stored ResNet-18
# maps (frozen shared backbone, 7x7 tokens at 224 px), so a step is only the transformer (2+2
# layers, 25 queries: a synthetic room rarely shows more objects) and the Hungarian matching.
# Its measured held-out mAP is in docs/benchmarks.md.
_CPU_DETR = DetrTrainConfig(
    inputs="resnet18_maps",
    num_queries=25,
    encoder_layers=2,
    decoder_layers=2,
    ffn_dim=512,
    dropout=0.0,
    image_size=224,
    steps=3000,
    batch_size=32,
    lr=3e-4,
    lr_backbone=0.0,
    warmup_steps=100,
    flip=False,
    log_every=250,
)

# RT-DETR-R18-like, shrunk for 2 CPU cores: the DETR family's fast-converging member (dense
# query initialisation from encoder tokens, denoising, varifocal loss) on the pixels at 224 px,
# the backbone (the dataset's ResNet-18) trained with it in bf16, plus the dense one-to-many
# loss on the encoder tokens (chosen on val mAP: 0.268 vs 0.199 without). Its measured held-out
# mAP is in docs/perception.md.
_CPU_RTDETR = DetrTrainConfig(
    arch="rt_detr",
    inputs="pixels",
    num_queries=30,
    num_denoising=30,
    d_model=256,
    encoder_hidden_dim=128,
    hidden_expansion=0.5,
    encoder_layers=1,
    decoder_layers=3,
    ffn_dim=1024,
    dropout=0.0,
    image_size=224,
    steps=1400,
    batch_size=16,
    lr=4e-4,
    lr_backbone=2e-4,
    warmup_steps=100,
    flip=True,
    freeze_backbone_bn=False,
    dense_aux=1.0,
    train_bf16=True,
    log_every=100,
    # 2 training rooms per type are too few for the detector; these 80 gave +0.06 mAP on val
    # and test at equal steps (docs/perception.md, "More training rooms for the detector").
    rooms_per_type=20,
    room_views=200,
)

# Not a DETR: the dense CenterNet-style detector (cogrnav.perception.centernet), the centre
# pretraining's recipe with the offset head, on the same 80 training rooms as RT-DETR. 1,500
# steps fit the 30-minute goal (22.8 min, test mAP 0.555); 2,000 gave 0.582 in 30.9 min
# (docs/perception.md, "A dense CenterNet head").
_CPU_CENTERNET = dataclasses.replace(
    _CPU_RTDETR,
    arch="centernet",
    steps=1500,
    lr=1e-3,
    lr_backbone=1e-3,
    dense_aux=0.0,
)

# The DETR family on the dense stage above: the same trunk, heads, rooms and schedule, plus a
# 2-layer DETR decoder over the top-50 heatmap peaks trained with the set loss (Efficient-DETR-
# style two-stage; cogrnav.perception.centernet.ProposalDecoder), at RT-DETR's transformer lr.
_CPU_CENTERNET_DETR = dataclasses.replace(
    _CPU_CENTERNET,
    arch="centernet_detr",
    lr=4e-4,
    lr_backbone=1e-3,
    num_queries=50,
    decoder_layers=2,
    attention_heads=4,
    ffn_dim=512,
)

DENSE_ARCHS = ("centernet", "centernet_detr")
"""The detector families whose trunk is the project's ResNet-18 trained from random weights
(:mod:`cogrnav.perception.centernet`): their trunk can serve as the agent's backbone."""

DETR_PRESETS: dict[tuple[str, str], DetrTrainConfig] = {
    ("quick", "detr"): _CPU_DETR,
    ("quick", "rt_detr"): _CPU_RTDETR,
    ("quick", "centernet"): _CPU_CENTERNET,
    ("smoke", "centernet"): dataclasses.replace(
        _CPU_CENTERNET, steps=4, batch_size=2, image_size=64, log_every=0, rooms_per_type=0
    ),
    ("quick", "centernet_detr"): _CPU_CENTERNET_DETR,
    ("smoke", "centernet_detr"): dataclasses.replace(
        _CPU_CENTERNET_DETR, steps=4, batch_size=2, image_size=64, log_every=0, rooms_per_type=0
    ),
    ("smoke", "rt_detr"): dataclasses.replace(
        _CPU_RTDETR,
        steps=4,
        batch_size=2,
        image_size=64,
        num_queries=10,
        num_denoising=10,
        decoder_layers=1,
        log_every=0,
        rooms_per_type=0,  # the smoke world's own rooms: rendering 80 more would dwarf 4 steps
    ),
}
"""Detector schedules for ``(preset, arch)`` pairs other than a preset's own ``detr``
(``cogrnav detector train --arch``)."""

PRESETS: dict[str, PerceptionConfig] = {
    "smoke": PerceptionConfig(
        pretrain_steps=3,
        pretrain_batch=4,
        pretrain_image_size=64,
        batch_size=16,
        detr=dataclasses.replace(
            _CPU_DETR,
            inputs="pixels",
            steps=4,
            batch_size=2,
            image_size=64,
            num_queries=10,
            lr_backbone=2e-5,
            log_every=0,
        ),
        progress=False,
    ),
    "quick": PerceptionConfig(
        pretrain_steps=200,
        pretrain_batch=16,
        pretrain_image_size=96,
        detr=_CPU_RTDETR,
    ),
    "paper": PerceptionConfig(
        pretrain_steps=5000,
        pretrain_batch=64,
        pretrain_image_size=224,
        batch_size=128,
        device="cuda",
        # The lineage's 300 px DETR, bf16 autocast; 64 images a step fit an 80 GB GPU easily.
        detr=DetrTrainConfig(batch_size=64, train_bf16=True),
    ),
}
