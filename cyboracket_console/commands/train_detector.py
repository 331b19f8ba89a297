"""`cyboracket train-detector`: render a domain-randomised data set and train the ball detector."""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

log = logging.getLogger(__name__)

# The weights `cyboracket console` and `detect` load by default (pipeline/perception/detector.py's
# DEFAULT_WEIGHTS; not imported here, which would pull torch into `--help`).
SHIPPED_WEIGHTS = Path(__file__).resolve().parents[2] / "pipeline" / "perception" / "weights" / "ball_detector.pt"


def register(subparsers: argparse._SubParsersAction) -> None:
    from cyboracket_console.cli import DefaultsHelpFormatter

    p = subparsers.add_parser(
        "train-detector",
        help="train the YOLO-style ball detector on rendered frames",
        description=(
            "Render a domain-randomised data set of head-camera frames in MuJoCo, cut training crops around the "
            "balls (and hard negatives), train BallDetectorNet (CenterNet-style, stride 4) with AdamW and a one-cycle "
            "schedule, and report crop-level precision and recall on a held-out tenth. Writes the weights (.pt) and a "
            ".json sidecar describing the data and the training to a new file in the working directory "
            "(ball_detector_<date>-<time>.pt) unless --out says where; the shipped weights are replaced only with "
            "--replace-shipped."
        ),
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("--frames", type=int, default=3500, help="rendered frames in the training set")
    p.add_argument("--epochs", type=int, default=15, help="passes over the crops")
    p.add_argument("--seed", type=int, default=1, help="data-set and initialisation seed")
    p.add_argument("--out", type=Path, default=None,
                   help="weights file (.pt); a .json sidecar is written next to it "
                        "(default: a new ball_detector_<date>-<time>.pt in the working directory)")
    p.add_argument("--replace-shipped", action="store_true",
                   help=f"write over the shipped weights ({SHIPPED_WEIGHTS}) that console and detect load by default")
    p.add_argument("--cache", type=Path, help="reuse/save the rendered crops here (.npz), to skip re-rendering")
    p.add_argument("--crop", type=int, default=64, help="training crop size [px], multiple of 8")
    p.add_argument("--batch", type=int, default=64, help="batch size")
    p.add_argument("--lr", type=float, default=3e-3, help="AdamW learning rate")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    p.add_argument("--max-steps", type=int, default=0, help="stop after this many optimiser steps (0 = no limit)")
    p.add_argument("--no-hard-negatives", dest="hard_negatives", action="store_false",
                   help="skip the extra crop on each frame's most ball-coloured / textured patch")
    p.add_argument("--width", type=int, default=848, help="render width [px] of the training frames (the head camera's)")
    p.add_argument("--height", type=int, default=480, help="render height [px] of the training frames")
    p.add_argument("--init", type=Path, help="start from these weights (.pt) instead of a random initialisation")
    p.add_argument("--range-m", type=float, nargs=2, metavar=("NEAR", "FAR"),
                   help="ball range [m] of the rendered frames (default: sim.detector_dataset.DatasetConfig's)")
    p.add_argument("--p-occlusion", type=float, help="chance of a pole partly in front of the ball (default: DatasetConfig's)")
    p.add_argument("--p-motion-blur", type=float, help="chance of a motion-blurred ball (default: DatasetConfig's)")
    p.add_argument("--p-distractor", type=float, help="chance of each distractor ball being in view (default: DatasetConfig's)")
    p.add_argument("--extra-cache", type=Path, action="append", default=[],
                   help="crops (.npz written by --cache) of another rendering to train on as well (repeatable)")
    p.set_defaults(func=run)


def weights_destination(out: Path | None, replace_shipped: bool, *, now: float | None = None) -> Path:
    """Where the trained weights go; raises ValueError when that would clobber the shipped ones unasked.

    No --out: a new, not yet existing ``ball_detector_<date>-<time>[-n].pt`` in the working directory.
    """
    shipped = SHIPPED_WEIGHTS.resolve()
    if replace_shipped:
        if out is not None and out.resolve() != shipped:
            raise ValueError("--replace-shipped writes the shipped weights; drop --out")
        return shipped
    if out is not None:
        if out.resolve().with_suffix(".pt") == shipped:  # the .pt itself or its .json sidecar
            raise ValueError(f"--out {out} is the shipped weights; pass --replace-shipped to write over them")
        if out.suffix != ".pt":
            raise ValueError(f"--out must name a .pt file, got {out}")
        return out
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    candidate = Path.cwd() / f"ball_detector_{stamp}.pt"
    n = 1
    while candidate.exists() or candidate.with_suffix(".json").exists():
        n += 1
        candidate = Path.cwd() / f"ball_detector_{stamp}-{n}.pt"
    return candidate


def run(args: argparse.Namespace) -> int:
    try:  # before minutes of rendering and training
        out_path = weights_destination(args.out, args.replace_shipped)
        out_path.parent.mkdir(parents=True, exist_ok=True)
    except (ValueError, OSError) as exc:
        print(f"cyboracket train-detector: error: {exc}", file=sys.stderr)
        return 2
    args.out = out_path
    import numpy as np
    import torch
    from tqdm import tqdm

    from pipeline.perception.detector_net import BallDetectorNet, DetectorNetConfig, STRIDE, build_targets, count_parameters, detection_loss
    from sim.detector_dataset import DatasetConfig, DetectorDatasetRenderer, training_crops
    from sim.rgbd_camera import RgbdCameraConfig

    if args.frames <= 0 or args.epochs <= 0 or args.crop % 8:
        log.error("--frames and --epochs must be positive and --crop a multiple of 8")
        return 2
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    overrides = {k: v for k, v in (("range_m", tuple(args.range_m) if args.range_m else None), ("p_occlusion", args.p_occlusion),
                                    ("p_motion_blur", args.p_motion_blur), ("p_distractor", args.p_distractor)) if v is not None}
    dataset_config = DatasetConfig(camera=RgbdCameraConfig(width=args.width, height=args.height), **overrides)
    images, heats, regs, masks = [], [], [], []
    out_hw = (args.crop // STRIDE, args.crop // STRIDE)
    t0 = time.perf_counter()
    if args.cache is not None and args.cache.is_file():
        cached = np.load(args.cache)
        resolution = tuple(int(r) for r in cached["resolution"]) if "resolution" in cached else (424, 240)
        if (int(cached["seed"]) != args.seed or int(cached["frames"]) != args.frames or cached["images"].shape[1] != args.crop
                or resolution != (args.width, args.height) or str(cached.get("overrides", "{}")) != json.dumps(overrides)):
            log.error("cache %s was rendered with other settings; delete it or drop --cache", args.cache)
            return 2
        images, heats, regs, masks = (cached[k] for k in ("images", "heats", "regs", "masks"))
    else:
        renderer = DetectorDatasetRenderer(dataset_config, seed=args.seed)
        try:
            for sample in tqdm(renderer.samples(args.frames, with_depth=False), total=args.frames, desc="render", unit="frame"):
                for crop in training_crops(sample, args.crop, rng, hard_negatives=args.hard_negatives):
                    h, r, m = build_targets(list(crop.boxes), list(crop.ignore), out_hw)
                    images.append(crop.image)
                    heats.append(h), regs.append(r), masks.append(m)
        finally:
            renderer.close()
        images, heats, regs, masks = (np.stack(a) for a in (images, heats, regs, masks))
        if args.cache is not None:
            np.savez(args.cache, images=images, heats=heats, regs=regs, masks=masks, seed=args.seed, frames=args.frames,
                     resolution=np.array([args.width, args.height]), overrides=json.dumps(overrides))
    extra = []
    for path in args.extra_cache:
        cached = np.load(path)
        if cached["images"].shape[1] != args.crop:
            log.error("extra cache %s holds %d px crops, not --crop %d", path, cached["images"].shape[1], args.crop)
            return 2
        extra.append({"cache": path.name, "seed": int(cached["seed"]), "frames": int(cached["frames"]), "crops": len(cached["images"])})
        images, heats, regs, masks = (np.concatenate([a, cached[k]]) for a, k in
                                      ((images, "images"), (heats, "heats"), (regs, "regs"), (masks, "masks")))
    render_s = time.perf_counter() - t0
    x_all = torch.from_numpy(images).permute(0, 3, 1, 2).contiguous()  # (N, 3, S, S) uint8
    heat_all, reg_all, mask_all = (torch.from_numpy(a) for a in (heats, regs, masks))
    n = x_all.shape[0]
    n_val = max(1, n // 10)
    perm = torch.from_numpy(rng.permutation(n))
    val_idx, train_idx = perm[:n_val], perm[n_val:]
    net_config = DetectorNetConfig()
    net = BallDetectorNet(net_config)
    if args.init is not None:
        from pipeline.perception.detector import load_net

        net = load_net(args.init).train()
        net_config = net.config
    opt = torch.optim.AdamW(net.parameters(), lr=args.lr, weight_decay=1e-4)
    steps_per_epoch = max(1, len(train_idx) // args.batch)
    total_steps = steps_per_epoch * args.epochs
    if args.max_steps:
        total_steps = min(total_steps, args.max_steps)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=args.lr, total_steps=total_steps, pct_start=0.1)
    step = 0
    t1 = time.perf_counter()
    bar = tqdm(total=total_steps, desc="train", unit="step")
    losses = []
    while step < total_steps:
        net.train()
        order = train_idx[torch.randperm(len(train_idx))]
        for i in range(steps_per_epoch):
            if step >= total_steps:
                break
            idx = order[i * args.batch : (i + 1) * args.batch]
            x = x_all[idx].float() / 255.0
            heat, reg, mask = heat_all[idx], reg_all[idx].clone(), mask_all[idx]
            flip = torch.rand(len(idx)) < 0.5
            x[flip] = x[flip].flip(-1)
            heat[flip], mask[flip] = heat[flip].flip(-1), mask[flip].flip(-1)
            reg[flip] = reg[flip].flip(-1)
            reg[flip, 0] = -reg[flip, 0]
            x = (x * torch.empty(len(idx), 1, 1, 1).uniform_(0.8, 1.2)).clamp(0, 1)
            loss = detection_loss(net(x), heat, reg, mask)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            step += 1
            losses.append(float(loss.detach()))
            bar.update(1)
            bar.set_postfix(loss=f"{np.mean(losses[-50:]):.3f}")
    bar.close()
    train_s = time.perf_counter() - t1
    metrics = _evaluate(net, x_all[val_idx], heat_all[val_idx])
    metrics.update(final_train_loss=float(np.mean(losses[-50:])), render_s=round(render_s, 1), train_s=round(train_s, 1))
    torch.save({"state_dict": net.state_dict(), "net_config": vars(net_config)}, args.out)
    sidecar = {
        "weights": args.out.name,
        "architecture": "BallDetectorNet (CenterNet-style, stride 4)",
        "parameters": count_parameters(net),
        "net_config": vars(net_config),
        "dataset": {"seed": args.seed, "frames": args.frames, "crops": n, "crop_px": args.crop,
                    "resolution": [dataset_config.camera.width, dataset_config.camera.height],
                    "fovy_deg": dataset_config.fovy_deg, "range_m": list(dataset_config.range_m),
                    "msaa_samples": dataset_config.camera.msaa_samples, "hard_negatives": args.hard_negatives,
                    "p_occlusion": dataset_config.p_occlusion, "p_motion_blur": dataset_config.p_motion_blur,
                    "p_distractor": dataset_config.p_distractor, "extra": extra},
        "training": {"epochs": args.epochs, "steps": step, "batch": args.batch, "lr": args.lr, "optimizer": "AdamW+OneCycle",
                     "augment": ["hflip", "brightness 0.8-1.2"], "threads": args.threads,
                     "init": args.init.name if args.init is not None else None},
        "metrics": metrics,
    }
    args.out.with_suffix(".json").write_text(json.dumps(sidecar, indent=2))
    log.info("wrote %s (%s)", args.out, metrics)
    print(json.dumps(metrics))
    print(f"wrote weights {args.out} and sidecar {args.out.with_suffix('.json')}"
          + (" (the shipped weights, used by default)" if args.replace_shipped else
             f"; use them with --weights {args.out}, or train with --replace-shipped to make them the default"))
    return 0


def _evaluate(net, x_val, heat_val) -> dict:
    """Crop-level precision/recall on held-out crops: a ball counts as found when a decoded centre
    (score >= 0.5) lies within 1.5 cells of its centre cell; peaks on ignored cells are not counted."""
    import numpy as np
    import torch

    from pipeline.perception.detector_net import STRIDE, decode_output

    net.eval()
    tp = fp = fn = 0
    with torch.inference_mode():
        for i in range(0, len(x_val), 256):
            out = net(x_val[i : i + 256].float() / 255.0).numpy()
            for o, heat in zip(out, heat_val[i : i + 256].numpy()):
                truth_cells = np.argwhere(heat >= 1.0)[:, ::-1] + 0.5  # (k, 2) as (x, y) cell centres
                boxes, _ = decode_output(o, 0.5, max_detections=5)
                found = np.zeros(len(truth_cells), bool)
                for b in boxes:
                    c = np.array([(b[0] + b[2]) / 2, (b[1] + b[3]) / 2]) / STRIDE
                    d = np.hypot(*(truth_cells - c).T) if len(truth_cells) else np.zeros(0)
                    if d.size and d.min() <= 1.5:
                        found[int(np.argmin(d))] = True
                    elif heat[min(int(c[1]), heat.shape[0] - 1), min(int(c[0]), heat.shape[1] - 1)] >= 0:
                        fp += 1
                tp += int(found.sum())
                fn += int((~found).sum())
    return {"val_crops": int(len(x_val)), "val_precision": tp / max(tp + fp, 1), "val_recall": tp / max(tp + fn, 1)}
