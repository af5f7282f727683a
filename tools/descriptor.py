"""The colour-and-texture descriptor model: a DINOv2-shaped ONNX stand-in built from fixed filters.

DINOv2 weights cannot be downloaded here, so `assets/descriptor.onnx` gives the real ONNX
path (preprocessing, batching, token slicing, scoring) something meaningful to embed. It has
DINOv2's interface: input `pixel_values` [B, 3, H, W] (ImageNet-normalised, H and W multiples
of 14), output `last_hidden_state` [B, 1 + 4 + P, D] with CLS, 4 registers, then the P patch
tokens row-major.

Per 14×14 patch it computes 30 raw features (`RAW_FEATURES`):
- colour moments: mean and standard deviation of luminance L = (R+G+B)/3, red-green
  (R-G)/2 and yellow-blue (R+G-2B)/4, on RGB in [0, 1] (the model undoes the normalisation);
- a soft colour histogram: the square root of the patch's mean soft assignment (softmax of
  -distance²/2t²) of each pixel's colour to 12 colour prototypes (k-means centres);
- texture: log(0.004 + mean |response|) of Gaussian-derivative filters (σ = 1 px) in 4
  directions plus a Laplacian of Gaussian, on L at full and at half resolution (≈2 px);
- colour edges: log(0.004 + mean gradient magnitude) of each chroma channel (σ = 1 px).
It appends the same 30 averaged over the 3×3 neighbourhood of patches (some context, as a
ViT's patch tokens have), subtracts fixed means and projects with a fixed [60, 48] matrix.
The graph subtracts each mean where its feature is computed, and never takes a difference of
two large values (see `build_descriptor`), so a runtime that rounds every op to bf16
(OpenVINO's `INFERENCE_PRECISION_HINT=bf16`) stays within 0.1% of f32 in patch cosine.

The projection is calibrated without labels: features are standardised and whitened, then
the 48 directions kept are those whose values agree most between patches 6 patches apart
(they follow regions, not pixel noise), each weighted by that agreement times the square
root of the norm of its loadings (its covariances with the 60 standardised features). The photos get 80% of the weight in these
statistics and the procedural mosaics 20%, so "unrelated" means unrelated on a reef.

The calibration (`calibrate`) reads the reef photos and procedural textures and returns plain
numbers (`descriptor_calibration.json`); `build_descriptor` turns those numbers into the model
deterministically, so the committed model can be rebuilt without the photos.
"""
import numpy as np

from onnx_graph import GraphBuilder, float_output, image_input

PATCH = 14
REGISTERS = 4
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)
# Opponent colour space: luminance, red-green, yellow-blue (each within [-1, 1] for RGB in [0, 1]).
OPPONENT = np.array([[1 / 3, 1 / 3, 1 / 3], [1 / 2, -1 / 2, 0], [1 / 4, 1 / 4, -1 / 2]], np.float32)
ORIENTATIONS = 4  # derivative directions 0°, 45°, 90°, 135° (0° = d/dx, which finds vertical edges)
ENERGY_EPS = 0.004  # about one grey level per pixel: the floor under log energies
COLOUR_BINS = 12
CONTEXT = 3  # side of the neighbourhood of patches averaged into the context features
OUT_DIM = 48
NEIGHBOUR_OFFSET = 6  # patches apart, for the calibration's region-agreement criterion


def _raw_feature_names():
    names = ["mean_L", "mean_RG", "mean_YB", "std_L", "std_RG", "std_YB"]
    names += [f"colour_bin{i}" for i in range(COLOUR_BINS)]
    for scale in (1, 2):
        names += [f"grad{ORIENTATIONS}_s{scale}_o{k * 180 // ORIENTATIONS}" for k in range(ORIENTATIONS)]
        names += [f"blob_s{scale}"]
    names += ["chroma_grad_RG", "chroma_grad_YB"]
    return names


RAW_FEATURES = _raw_feature_names()
FEATURES = RAW_FEATURES + [f"ctx_{n}" for n in RAW_FEATURES]


def derivative_bank(sigma, orientations):
    """Oriented first derivatives of a Gaussian plus a Laplacian of Gaussian, as [K, 1, k, k].

    Each derivative kernel answers 1 to a unit ramp along its direction; the LoG is zero-mean
    and answers 1 to the bowl x² + y² (scale-normalised, so blobs of its size answer most).
    """
    radius = int(np.ceil(3 * sigma))
    ax = np.arange(-radius, radius + 1, dtype=np.float64)
    y, x = np.meshgrid(ax, ax, indexing="ij")
    g = np.exp(-(x**2 + y**2) / (2 * sigma**2))
    g /= g.sum()
    kx = x * g / (x * x * g).sum()
    ky = y * g / (y * y * g).sum()
    kernels = [np.cos(np.pi * k / orientations) * kx + np.sin(np.pi * k / orientations) * ky
               for k in range(orientations)]
    log = ((x**2 + y**2) / sigma**2 - 2) * g
    log -= log.mean()
    log /= abs((log * (x**2 + y**2)).sum())
    kernels.append(log)
    return np.stack(kernels)[:, None].astype(np.float32), radius


def _reflect_conv(g, x, kernels, radius):
    padded = g.op("Pad", x, g.ints([0, 0, radius, radius, 0, 0, radius, radius]), mode="reflect")
    return g.op("Conv", padded, g.const(kernels))


def _pool(g, x, k):
    return g.op("AveragePool", x, kernel_shape=[k, k], strides=[k, k])


def _centred_log_energy(g, energy, centre):
    """log(ENERGY_EPS + energy) - centre, one centre per channel, computed as
    log((ENERGY_EPS + energy)·e^-centre): the value is already small where it is rounded (a
    bf16 runtime rounds every op's output, and log energies lie near -4)."""
    scale = np.exp(-np.asarray(centre, np.float64)).astype(np.float32).reshape(1, -1, 1, 1)
    return g.op("Log", g.op("Mul", g.op("Add", energy, g.const(ENERGY_EPS)), g.const(scale)))


def _softmax_channels(g, logits):
    """Softmax over axis 1, spelled out: onnxruntime's Softmax on a middle axis of NCHW is 8× slower."""
    top = g.op("ReduceMax", logits, axes=[1], keepdims=1)
    e = g.op("Exp", g.op("Sub", logits, top))
    return g.op("Div", e, g.op("ReduceSum", e, g.ints([1]), keepdims=1))


def _colour_logits(g, opp, cal):
    """Soft assignment logits of each pixel's opponent colour x to the colour prototypes c_k:
    -|s⊙x - c_k|² / (2t²), [B, K, H, W].

    Spelled out as a sum of squared differences, not expanded into a 1×1 conv
    ((s⊙c_k)·x / t² - |c_k|² / (2t²), equal up to a term that cancels in the softmax): those
    two terms are large and cancel, so a runtime that rounds the weights to bf16 moves the
    shares by percents.
    """
    protos = np.asarray(cal["colour_prototypes"], np.float32)
    scale = np.asarray(cal["colour_scale"], np.float32)
    t2 = float(cal["colour_temperature"]) ** 2
    scaled = g.op("Unsqueeze", g.op("Mul", opp, g.const(scale.reshape(1, 3, 1, 1))), g.ints([1]))
    diff = g.op("Sub", scaled, g.const(protos[None, :, :, None, None]))  # [B, K, 3, H, W]
    dist2 = g.op("ReduceSum", g.op("Mul", diff, diff), g.ints([2]), keepdims=0)
    return g.op("Mul", dist2, g.const(np.float32(-1 / (2 * t2))))


def build_descriptor(cal, stage="final"):
    """The descriptor graph. `stage` stops early for calibration.

    - "colour": per-pixel opponent colour [B, 3, H, W] (needs no calibration);
    - "features": the 60 uncentred features per patch [B, 60, H/14, W/14] (needs the prototypes);
    - "final": the model itself (needs everything).

    Every feature is centred where it is computed (by the calibration's `centre`; zero for
    "features"), never as a difference of two large rounded values: a standard deviation is
    the root of the mean squared deviation from the patch mean, a log energy is centred
    inside the log, the colour logits are squared distances. In exact arithmetic this is the
    textbook formula; in f32 it differs at rounding level; in bf16 (OpenVINO rounds every
    op's output) it keeps the patch cosine against f32 above 0.999 where the expanded
    formulas lost 0.5%.
    """
    g = GraphBuilder("reefscout_descriptor")
    rgb = g.op("Add", g.op("Mul", "pixel_values", g.const(IMAGENET_STD.reshape(1, 3, 1, 1))),
               g.const(IMAGENET_MEAN.reshape(1, 3, 1, 1)))
    opp = g.op("Conv", rgb, g.const(OPPONENT[:, :, None, None]))
    if stage == "colour":
        g.op("Identity", opp, name="colour")
        return g.model([image_input()], [float_output("colour", ["batch", 3, "height", "width"])])

    n_raw, n_features = len(RAW_FEATURES), len(FEATURES)
    centre = np.zeros(n_features, np.float32) if stage == "features" else \
        np.asarray(cal["centre"], np.float32)
    raw_centre, ctx_centre = centre[:n_raw], centre[n_raw:]
    at = {name: i for i, name in enumerate(RAW_FEATURES)}

    def centre_of(first, count):
        return raw_centre[at[first]:at[first] + count].reshape(1, count, 1, 1)

    # Colour moments in opponent space: the patch mean and the root mean squared deviation
    # from it (each pixel minus its patch's mean, brought back by nearest-neighbour Resize).
    opp_c = g.op("Sub", opp, g.const(centre_of("mean_L", 3)))
    mean = _pool(g, opp_c, PATCH)
    patch_scale = g.const(np.array([1, 1, PATCH, PATCH], np.float32))
    up = g.op("Resize", mean, "", patch_scale, mode="nearest",
              coordinate_transformation_mode="asymmetric", nearest_mode="floor")
    dev = g.op("Sub", opp_c, up)
    var = _pool(g, g.op("Mul", dev, dev), PATCH)
    std = g.op("Sub", g.op("Sqrt", g.op("Add", var, g.const(1e-6))), g.const(centre_of("std_L", 3)))
    # Soft colour histogram (Hellinger: square root of the bin shares).
    shares = _softmax_channels(g, _colour_logits(g, opp, cal))
    hist = g.op("Sub", g.op("Sqrt", _pool(g, shares, PATCH)),
                g.const(centre_of("colour_bin0", COLOUR_BINS)))
    # Oriented gradient and blob energy of the luminance at two scales: σ=1 px at full
    # resolution and σ=1 px at half resolution (≈2 px).
    lum = g.op("Slice", opp, g.ints([0]), g.ints([1]), g.ints([1]))
    bank, radius = derivative_bank(1.0, ORIENTATIONS)
    texture = []
    for scale, image, pool in [(1, lum, PATCH), (2, _pool(g, lum, 2), PATCH // 2)]:
        first = f"grad{ORIENTATIONS}_s{scale}_o0"
        energy = _pool(g, g.op("Abs", _reflect_conv(g, image, bank, radius)), pool)
        texture.append(_centred_log_energy(g, energy, centre_of(first, ORIENTATIONS + 1)))
    # Gradient magnitude of the two chroma channels (colour edges: stripes, spots, rims).
    chroma = g.op("Slice", opp, g.ints([1]), g.ints([3]), g.ints([1]))
    chroma_bank = np.zeros((4, 2, bank.shape[2], bank.shape[3]), np.float32)
    for c in range(2):
        chroma_bank[2 * c, c] = bank[0, 0]  # d/dx
        chroma_bank[2 * c + 1, c] = bank[ORIENTATIONS // 2, 0]  # d/dy
    grads = _reflect_conv(g, chroma, chroma_bank, radius)
    pair_sum = np.array([[1, 1, 0, 0], [0, 0, 1, 1]], np.float32)[:, :, None, None]
    magnitude = g.op("Sqrt", g.op("Add", g.op("Conv", g.op("Mul", grads, grads), g.const(pair_sum)),
                                  g.const(1e-8)))
    chroma_energy = _centred_log_energy(g, _pool(g, magnitude, PATCH), centre_of("chroma_grad_RG", 2))

    raw = g.op("Concat", mean, std, hist, *texture, chroma_energy, axis=1)  # centred
    pad = CONTEXT // 2
    # The context features' own centre differs from the raw one by a constant: an average of
    # centred values plus that constant is the average minus its centre.
    context = g.op("Add", g.op("AveragePool", raw, kernel_shape=[CONTEXT, CONTEXT], strides=[1, 1],
                               pads=[pad] * 4, count_include_pad=0),
                   g.const((raw_centre - ctx_centre).reshape(1, n_raw, 1, 1)))
    features = g.op("Concat", raw, context, axis=1)  # [B, F, h, w]
    if stage == "features":
        g.op("Identity", features, name="features")
        return g.model([image_input()],
                       [float_output("features", ["batch", n_features, "rows", "cols"])])

    projection = np.asarray(cal["projection"], np.float32)  # [F, D]
    registers = np.asarray(cal["registers"], np.float32)  # [4, D]
    dim = projection.shape[1]
    flat = g.op("Transpose", g.op("Reshape", features, g.ints([0, n_features, -1])), perm=[0, 2, 1])
    patches = g.op("MatMul", flat, g.const(projection))  # [B, P, D]
    cls = g.op("ReduceMean", patches, axes=[1], keepdims=1)  # [B, 1, D]
    batch = g.op("Slice", g.op("Shape", "pixel_values"), g.ints([0]), g.ints([1]))
    reg_shape = g.op("Concat", batch, g.ints([REGISTERS, dim]), axis=0)
    regs = g.op("Expand", g.const(registers[None]), reg_shape)
    g.op("Concat", cls, regs, patches, axis=1, name="last_hidden_state")
    model = g.model([image_input()], [float_output("last_hidden_state", ["batch", "tokens", dim])],
                    doc="reefscout colour-and-texture descriptor with DINOv2's interface "
                        "(tools/make_models.py)")
    meta = {"patch_size": str(PATCH), "register_tokens": str(REGISTERS), "dim": str(dim),
            "features": ",".join(FEATURES)}
    for key, value in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    return model


# ---------------------------------------------------------------- calibration

def load_photo(path, size=518):
    """Resize the shorter side to `size` (bicubic), centre-crop, ImageNet-normalise: [3, S, S]."""
    from PIL import Image

    im = Image.open(path).convert("RGB")
    w, h = im.size
    s = size / min(w, h)
    im = im.resize((max(size, round(w * s)), max(size, round(h * s))), Image.BICUBIC)
    w, h = im.size
    left, top = (w - size) // 2, (h - size) // 2
    a = np.asarray(im.crop((left, top, left + size, top + size)), np.float32) / 255.0
    return ((a - IMAGENET_MEAN) / IMAGENET_STD).transpose(2, 0, 1)


def _blur(field, sigma):
    """Periodic Gaussian blur through the FFT (fine for synthetic textures)."""
    h, w = field.shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    kernel = np.exp(-2 * (np.pi * sigma) ** 2 * (fx**2 + fy**2))
    return np.real(np.fft.ifft2(np.fft.fft2(field) * kernel))


def procedural_texture(rng, h, w):
    """One random texture [h, w, 3] in [0, 1]: a grating, blobs, checks, dots, strokes or flat."""
    colours = rng.uniform(0.05, 0.95, size=(2, 3))
    kind = rng.integers(6)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    if kind == 0:  # grating
        theta, period = rng.uniform(0, np.pi), rng.uniform(3, 24)
        t = 0.5 + 0.5 * np.sin(2 * np.pi * (x * np.cos(theta) + y * np.sin(theta)) / period)
    elif kind == 1:  # blobs: smoothed noise, hard or soft
        t = _blur(rng.standard_normal((h, w)), rng.uniform(1, 6))
        t = (t - t.mean()) / (t.std() + 1e-9)
        t = 1 / (1 + np.exp(-t * rng.uniform(1, 6)))
    elif kind == 2:  # checks
        side = rng.uniform(3, 20)
        t = ((np.floor(x / side) + np.floor(y / side)) % 2).astype(np.float64)
    elif kind == 3:  # dots
        t = np.zeros((h, w))
        radius = rng.uniform(1.5, 6)
        for cy, cx in rng.uniform(0, 1, size=(int(h * w / (radius * radius * 12)) + 1, 2)):
            t[(y - cy * h) ** 2 + (x - cx * w) ** 2 <= radius**2] = 1.0
    elif kind == 4:  # strokes: thick random segments, a crude branching structure
        t = np.zeros((h, w))
        width = rng.uniform(1, 4)
        for _ in range(int(h * w / 600) + 1):
            (y0, x0), ang, length = rng.uniform(0, 1, 2) * (h, w), rng.uniform(0, np.pi), rng.uniform(8, 30)
            d = np.abs((x - x0) * np.sin(ang) - (y - y0) * np.cos(ang))
            along = (x - x0) * np.cos(ang) + (y - y0) * np.sin(ang)
            t[(d <= width) & (along >= 0) & (along <= length)] = 1.0
    else:  # flat colour
        t = np.zeros((h, w))
    img = colours[0] * (1 - t[..., None]) + colours[1] * t[..., None]
    img += rng.normal(0, rng.uniform(0.005, 0.05), size=img.shape)
    return np.clip(img, 0, 1)


def procedural_mosaic(rng, size=518, tiles=3):
    """A `size`² image of tiles×tiles random textures, tile edges on patch boundaries, normalised."""
    side = size // PATCH
    edges = [round(k * side / tiles) * PATCH for k in range(tiles + 1)]
    img = np.zeros((size, size, 3))
    for r in range(tiles):
        for c in range(tiles):
            h, w = edges[r + 1] - edges[r], edges[c + 1] - edges[c]
            img[edges[r]:edges[r + 1], edges[c]:edges[c + 1]] = procedural_texture(rng, h, w)
    return ((img.astype(np.float32) - IMAGENET_MEAN) / IMAGENET_STD).transpose(2, 0, 1)


def kmeans(data, k, rng, iters=40):
    """Plain k-means with k-means++ seeding; returns centres and each point's distance to its own."""
    centres = [data[rng.integers(len(data))]]
    for _ in range(k - 1):
        d2 = np.min(((data[:, None] - np.asarray(centres)[None]) ** 2).sum(-1), axis=1)
        centres.append(data[rng.choice(len(data), p=d2 / d2.sum())])
    centres = np.asarray(centres)
    for _ in range(iters):
        nearest = ((data[:, None] - centres[None]) ** 2).sum(-1).argmin(1)
        for j in range(k):
            if (nearest == j).any():
                centres[j] = data[nearest == j].mean(0)
    d2 = ((data[:, None] - centres[None]) ** 2).sum(-1)
    return centres, np.sqrt(d2.min(1))


def _run(model, images, batch=4):
    import onnxruntime as ort

    session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    return np.concatenate([session.run(None, {"pixel_values": images[i:i + batch]})[0]
                           for i in range(0, len(images), batch)])


def _neighbour_pairs(z, offset):
    """Rows of z [N, F, h, w] paired with the patch `offset` to the right and `offset` below."""
    n, f = z.shape[:2]
    a = np.concatenate([z[:, :, :-offset, :].reshape(n, f, -1), z[:, :, :, :-offset].reshape(n, f, -1)], 2)
    b = np.concatenate([z[:, :, offset:, :].reshape(n, f, -1), z[:, :, :, offset:].reshape(n, f, -1)], 2)
    return a.transpose(0, 2, 1).reshape(-1, f), b.transpose(0, 2, 1).reshape(-1, f)


def calibrate(photos, seed=20261214, procedural=7, photo_weight=0.8, log=print):
    """Calibration constants from photo paths and `procedural` seeded texture mosaics."""
    rng = np.random.default_rng(seed)
    images = np.stack([load_photo(p) for p in photos]
                      + [procedural_mosaic(rng) for _ in range(procedural)]).astype(np.float32)
    log(f"calibrating on {len(photos)} photos and {procedural} procedural mosaics")

    colour = _run(build_descriptor(None, "colour"), images).transpose(0, 2, 3, 1).reshape(-1, 3)
    colour = colour[rng.choice(len(colour), 30000, replace=False)].astype(np.float64)
    scale = 1.0 / colour.std(0)
    protos, dist = kmeans(colour * scale, COLOUR_BINS, rng)
    cal = {"colour_scale": scale, "colour_prototypes": protos,
           "colour_temperature": float(np.median(dist))}

    feats = _run(build_descriptor(cal, "features"), images).astype(np.float64)  # [N, F, h, w]
    n, f = feats.shape[:2]
    # Each image's weight: the photos share `photo_weight` of the total, the mosaics the rest.
    n_photos = len(photos)
    image_w = np.where(np.arange(n) < n_photos, photo_weight / max(n_photos, 1),
                       (1 - photo_weight) / max(n - n_photos, 1))
    flat = feats.transpose(0, 2, 3, 1).reshape(-1, f)
    patch_w = np.repeat(image_w / feats[0, 0].size, feats[0, 0].size)
    centre = patch_w @ flat
    spread = np.sqrt(patch_w @ (flat - centre) ** 2) + 1e-9
    zf = (flat - centre) / spread
    cov = (zf * patch_w[:, None]).T @ zf
    evals, evecs = np.linalg.eigh(cov)
    keep = evals > 1e-6 * evals.max()
    whiten = evecs[:, keep] / np.sqrt(evals[keep])
    z = np.einsum("nfhw,fk->nkhw", (feats - centre[None, :, None, None]) / spread[None, :, None, None], whiten)
    agreement = 0
    for i in range(n):
        a, b = _neighbour_pairs(z[i:i + 1], NEIGHBOUR_OFFSET)
        agreement = agreement + image_w[i] * (a.T @ b + b.T @ a) / (2 * len(a))
    if whiten.shape[1] < OUT_DIM:
        raise ValueError(f"the features span only {whiten.shape[1]} directions, fewer than {OUT_DIM}")
    lam, dirs = np.linalg.eigh(agreement)  # correlation between patches 6 apart, per direction
    order = np.argsort(-lam)[:OUT_DIM]
    lam, dirs = lam[order], dirs[:, order]
    basis = whiten @ dirs  # z -> unit-variance components, most region-like first
    loading = np.linalg.norm(cov @ basis, axis=0)  # how much feature variance each carries
    weights = np.maximum(lam, 0.0) * np.sqrt(loading)
    projection = (basis * weights) / spread[:, None]
    # Fix each direction's sign (eigh leaves it free) so the constants are reproducible.
    projection *= np.sign(projection[np.abs(projection).argmax(0), np.arange(OUT_DIM)])
    tokens = (flat - centre) @ projection
    norm = float(np.sqrt(patch_w @ (tokens**2).sum(1)))
    regs = rng.standard_normal((REGISTERS, OUT_DIM))
    regs *= norm / np.linalg.norm(regs, axis=1, keepdims=True)
    log(f"region agreement of the kept directions: {np.round(lam[:8], 2)} ... {lam[-1]:.2f}")
    cal.update(centre=centre, projection=projection, registers=regs,
               agreement=lam, mean_token_norm=norm)
    return cal


def calibration_to_json(cal):
    out = {}
    for key, value in cal.items():
        arr = np.asarray(value, np.float64)
        out[key] = float(np.float32(arr)) if arr.ndim == 0 else np.float32(arr).tolist()
    out["features"] = FEATURES
    return out
