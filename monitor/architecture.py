"""What a FINO-Net is built from: its architecture (`FinoNetConfig`) and the named presets, the paper's and the
compact CPU default. Plain dataclasses without torch, so that a config can be read, checked and compared
without building a network (`monitor.model` builds it)."""

from __future__ import annotations

from dataclasses import dataclass, replace

# Number of vision channels per modality variant (frames carry channels in the order R, G, B, D).
VISION_CHANNELS = {"rgb": 3, "depth": 1, "rgbd": 4, "audio": 0, "rgbda": 4}
MODALITIES = tuple(VISION_CHANNELS)
PRESETS = ("paper", "compact")


@dataclass
class FinoNetConfig:
    """Architecture of one FINO-Net. The defaults are the paper's (see `preset`)."""

    modalities: str
    """"rgb" | "depth" | "rgbd" | "audio" | "rgbda": which inputs the network takes."""
    num_classes: int
    """Number of logits: 2 for detection, 6 for classification, 5 for the cascaded failure type."""
    image_size: int = 224
    """Side of the square frame crop fed to the vision branch, in pixels."""
    filters: tuple[int, int, int] = (64, 128, 128)
    """Channels of the convs and the ConvLSTM in each of the 3 vision blocks."""
    padded: bool = False
    """Pad the 3x3 convs ("same"); the paper leaves them unpadded. ConvLSTMs are always padded."""
    stem_stride: int = 1
    """Stride of block 1's first conv (the paper's: 1). 2 reads a frame at twice the side for about the cost
    of one at the side: a learnt filter keeps a one-pixel detail (a grain on the table) that resizing the
    frame down would average away. Not in the paper. The compact preset keeps stride 1, which learnt better on
    twin data (see docs/experiments.md)."""
    pooled: bool = False
    """False: flatten the last ConvLSTM step (paper, 128x24x24); True: global average pool it."""
    n_frames: int = 8
    """Frames per sequence (4 from the approach, 4 from the retreat)."""
    n_mfcc: int = 20
    """MFCC coefficients per audio window."""
    audio_windows: int = 512
    """MFCC windows after pad/clip (32 ms hop -> 16.4 s)."""
    audio_filters: int = 64
    """Channels of both audio convs; also the length of the audio feature vector."""
    audio_kernel: int = 32
    """Time extent (in windows) of both audio convs; the first conv spans all n_mfcc coefficients."""
    fc: int = 1024
    """Width of the fusion FC layer of every variant that sees frames."""
    audio_fc: int = 64
    """Width of the FC layer of the audio-only variant (the paper: a single FC of 64)."""
    dropout: float = 0.4
    """Dropout after the fusion FC layer."""
    block_dropout: float = 0.4
    """Dropout after every conv and ConvLSTM except block 1's first conv and block 3's ConvLSTM (the paper's
    "central dropout"), and after both audio convs."""
    frame_delta: bool = False
    """Each frame enters the network with its difference from the sequence's first frame as extra channels:
    what changed since the action began (a displaced neighbour, a tipped object, grains on the table) made
    explicit, not left for the recurrence to find. Not in the paper. Trees on such first-to-last frame differences
    beat the compact FINO-Net without it (see docs/experiments.md)."""
    input_norm: bool = False
    """A BatchNorm over the input channels before block 1's first conv, so that each enters at unit scale. Not
    in the paper. Without it a depth change is invisible beside a colour change: depth is metres / 3, so an
    object moved by 1 cm changes its channel by 0.003, colour changes by 0.1 and more."""
    stem_shortcut: bool = False
    """The last frame's stem (block 1's convs and pool), mean- and max-pooled over space, joins the fusion
    beside the recurrent features (2 x filters[0] more): with `frame_delta` it holds what changed since the
    action began, a short path from the evidence to the verdict that the three stacked ConvLSTMs are slow
    to learn from a few hundred recordings. Not in the paper."""
    views: int = 1
    """Images per frame, each of the modality's channels: 1, the FINO-Net crop (the paper); 2, also the window
    around the gripper (`FeatureConfig.hand_window_px`). The same vision encoder reads every view (its weights
    shared: a view is one more image, not another task) and their features are concatenated. Not in the paper."""
    spatial_dropout: bool = False
    """Block dropout drops whole feature maps (Dropout2d/1d) instead of single activations (the paper's).
    Much cheaper on a CPU, where element-wise masks over every pixel are a large share of a compact training
    step (see docs/experiments.md)."""

    def __post_init__(self) -> None:
        self.filters = tuple(int(f) for f in self.filters)  # a config read back from JSON holds a list
        if self.modalities not in VISION_CHANNELS:
            raise ValueError(f"FinoNetConfig.modalities must be one of {MODALITIES}, got {self.modalities!r}")
        if self.num_classes < 2:
            raise ValueError(f"FinoNetConfig.num_classes must be >= 2, got {self.num_classes}")
        if len(self.filters) != 3 or min(self.filters) < 1:
            raise ValueError(f"FinoNetConfig.filters must be 3 positive ints, got {self.filters}")
        for name in ("views", "stem_stride", "n_frames", "n_mfcc", "audio_filters", "audio_kernel", "fc", "audio_fc"):
            if getattr(self, name) < 1:
                raise ValueError(f"FinoNetConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("dropout", "block_dropout"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"FinoNetConfig.{name} must be in [0, 1), got {getattr(self, name)}")
        if self.uses_vision and min(self.block_sizes) < 1:
            raise ValueError(
                f"FinoNetConfig.image_size {self.image_size} is too small for 3 "
                f"{'padded' if self.padded else 'unpadded'} blocks: spatial sizes per block would be {self.block_sizes}"
            )
        if self.uses_audio and self.audio_windows < 2 * self.audio_kernel - 1:
            raise ValueError(
                f"FinoNetConfig.audio_windows must be >= 2 * audio_kernel - 1 = {2 * self.audio_kernel - 1} "
                f"(two unpadded convs), got {self.audio_windows}"
            )

    @property
    def uses_vision(self) -> bool:
        return VISION_CHANNELS[self.modalities] > 0

    @property
    def uses_audio(self) -> bool:
        return self.modalities in ("audio", "rgbda")

    @property
    def view_channels(self) -> int:
        """Channels of one view: 3 (rgb), 1 (depth), 4 (rgbd, rgbda), 0 (audio)."""
        return VISION_CHANNELS[self.modalities]

    @property
    def vision_channels(self) -> int:
        """Channels of the frames tensor: the views' channels one after the other."""
        return self.view_channels * self.views

    @property
    def stem_channels(self) -> int:
        """Channels block 1's first conv takes (per view): the view's, doubled by `frame_delta`."""
        return self.view_channels * (2 if self.frame_delta else 1)

    @property
    def input_channels(self) -> list[int]:
        """Which of the preprocessed channels (R, G, B, D per view) this variant takes."""
        per_view = {"rgb": [0, 1, 2], "depth": [3]}.get(self.modalities, [0, 1, 2, 3])
        return [4 * view + c for view in range(self.views) for c in per_view]

    @property
    def block_sizes(self) -> tuple[int, int, int]:
        """Spatial side after each vision block (convs shrink by 2 when unpadded, block 1's first by its stride;
        pool halves, floored; the ConvLSTM keeps the size). Paper: 224 -> 110 -> 53 -> 24."""
        sizes, side, pad = [], self.image_size, int(self.padded)
        for block in range(3):
            side = (side + 2 * pad - 3) // (self.stem_stride if block == 0 else 1) + 1  # first conv
            side = (side + 2 * pad - 2) // 2  # second conv, pool
            sizes.append(side)
        return tuple(sizes)

    @property
    def stem_shape(self) -> tuple[int, int, int]:
        """(C, H, W) of one frame's stem (block 1's convs + pool), its views' stems one after the other."""
        return (self.views * self.filters[0], self.block_sizes[0], self.block_sizes[0])

    @property
    def vision_features(self) -> int:
        """Length of the vision feature vector: 128*24*24 = 73728 for the paper, filters[2] when pooled."""
        if not self.uses_vision:
            return 0
        shortcut = 2 * self.filters[0] if self.stem_shortcut else 0
        return self.views * (
            (self.filters[2] if self.pooled else self.filters[2] * self.block_sizes[2] ** 2) + shortcut
        )

    @property
    def audio_features(self) -> int:
        return self.audio_filters if self.uses_audio else 0


def preset(name: str, modalities: str, num_classes: int, views: int = 1) -> FinoNetConfig:
    """The paper's configuration (GPU scale, ~100 GMAC per decision) or the compact CPU default.

    compact: 32x32 crop, filters (32, 64, 64), padded convs, pooled features, audio filters 32 with kernel 16,
    FC 256, block dropout 0.1 of whole feature maps (0.4 everywhere starves a network this small),
    `frame_delta` (the change since the first frame as input of block 1's ConvLSTM), `input_norm` and
    `stem_shortcut`, which together raised the F1 on twin data. The crop is area-resized from the data's 64x64
    frames: a 32 px input learnt as well as 64 px at a third of the time, which bought the wider filters;
    flattening the last state instead of pooling it did not help (see docs/experiments.md). Chosen with
    benchmarks/monitor_latency.py so that one frame's stem takes <= 10 ms and a full decision <= 30 ms on one
    CPU thread.
    """
    paper = FinoNetConfig(modalities=modalities, num_classes=num_classes, views=views)
    if name == "paper":
        return paper
    if name == "compact":
        return replace(
            paper,
            image_size=32,
            filters=(32, 64, 64),
            padded=True,
            pooled=True,
            audio_filters=32,
            audio_kernel=16,
            fc=256,
            block_dropout=0.1,
            spatial_dropout=True,
            frame_delta=True,
            input_norm=True,
            stem_shortcut=True,
        )
    raise ValueError(f"unknown FinoNet preset {name!r}; choose one of {PRESETS}")
