#!/usr/bin/env python3
"""Train, evaluate and export the AvoHarvest YOLOv8n-seg avocado detector. Offline tooling only:
nothing in the application or its tests runs Python.

Reproduces the committed model from scratch (no downloaded weights: the network is built from
Ultralytics' bundled `yolov8n-seg.yaml`) on a dataset rendered by the simulator:

    cargo run --release -p avoharvest-sitl -- dataset --n 800 --seed 1 --out /tmp/avo800
    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install -r models/requirements.txt
    /tmp/venv/bin/python models/train.py --data /tmp/avo800 --epochs 32

It writes `models/avocado-yolov8n-seg.onnx` (exported at --export-size, height width), the test
split's metrics to `models/metrics.json`, and Ultralytics' own predictions on a few test images
(with the aligned depth) to `tests/fixtures/ultralytics/` so that the Rust detector can be
checked against them.
"""

import argparse
import json
import os
import shutil
import sys
import time
from pathlib import Path

# Before ultralytics is imported: never reach for the network (fonts, weights, hub, pip).
# Ultralytics 8.3.40 tests the value against "true" (case-insensitive); "1" would not do.
os.environ["YOLO_OFFLINE"] = "True"
os.environ.setdefault("YOLO_VERBOSE", "True")

REPO = Path(__file__).resolve().parent.parent


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="folder written by `avoharvest-sitl dataset`")
    p.add_argument("--epochs", type=int, default=32)
    p.add_argument("--imgsz", type=int, default=320, help="square training size (px)")
    p.add_argument("--export-size", type=int, nargs=2, default=[256, 320], metavar=("H", "W"),
                   help="ONNX input size; 640x480 frames letterbox into 320x240 inside 256x320")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--device", default="cpu", help="'cpu' or a CUDA index such as '0'")
    p.add_argument("--runs", type=Path, default=Path("/tmp/avoharvest-runs"))
    p.add_argument("--fixtures", type=int, default=3, help="test images whose predictions are kept")
    return p.parse_args()


def dataset_yaml(data: Path, runs: Path) -> Path:
    """The dataset's data.yaml with an absolute root (Ultralytics resolves relative roots
    against its own datasets folder)."""
    src = data / "data.yaml"
    if not src.is_file():
        sys.exit(f"{src}: not found; write the dataset first (`avoharvest-sitl dataset`)")
    lines = [l for l in src.read_text().splitlines() if not l.startswith("path:")]
    out = runs / "data.yaml"
    runs.mkdir(parents=True, exist_ok=True)
    out.write_text(f"path: {data.resolve()}\n" + "\n".join(lines) + "\n")
    return out


def main():
    args = parse_args()
    import torch
    import ultralytics
    from ultralytics import YOLO

    torch.set_num_threads(os.cpu_count() or 1)
    data_yaml = dataset_yaml(args.data, args.runs)
    model = YOLO("yolov8n-seg.yaml")  # architecture only, random initial weights
    t0 = time.time()
    model.train(
        data=str(data_yaml), epochs=args.epochs, imgsz=args.imgsz, batch=args.batch,
        workers=args.workers, device=args.device, pretrained=False, amp=False, plots=False,
        seed=0, deterministic=True, project=str(args.runs), name="train", exist_ok=True,
        patience=args.epochs, verbose=True,
    )
    train_s = time.time() - t0
    best = args.runs / "train" / "weights" / "best.pt"
    model = YOLO(str(best))
    m = model.val(data=str(data_yaml), split="test", imgsz=args.imgsz, batch=args.batch,
                  device=args.device, plots=False, project=str(args.runs), name="test",
                  exist_ok=True)
    h, w = args.export_size
    onnx = Path(model.export(format="onnx", imgsz=(h, w), simplify=False, dynamic=False,
                             opset=17, device="cpu"))
    dst = REPO / "models" / "avocado-yolov8n-seg.onnx"
    shutil.copyfile(onnx, dst)
    metrics = {
        "ultralytics": ultralytics.__version__,
        "torch": torch.__version__,
        "dataset": str(args.data), "epochs": args.epochs, "train_imgsz": args.imgsz,
        "export_imgsz_hw": [h, w], "device": args.device, "train_seconds": round(train_s, 1),
        "test": {
            "box_precision": float(m.box.mp), "box_recall": float(m.box.mr),
            "box_map50": float(m.box.map50), "box_map50_95": float(m.box.map),
            "mask_precision": float(m.seg.mp), "mask_recall": float(m.seg.mr),
            "mask_map50": float(m.seg.map50), "mask_map50_95": float(m.seg.map),
        },
    }
    (REPO / "models" / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(json.dumps(metrics, indent=2))
    write_fixtures(dst, args.data, (h, w), args.fixtures)


def write_fixtures(onnx: Path, data: Path, hw, n: int):
    """Ultralytics' own predictions (its pre- and post-processing around onnxruntime) on the
    first test images, for the Rust detector's agreement test."""
    from ultralytics import YOLO

    out = REPO / "tests" / "fixtures" / "ultralytics"
    out.mkdir(parents=True, exist_ok=True)
    import cv2
    import numpy as np
    from ultralytics.utils import ops

    model = YOLO(str(onnx), task="segment")
    images = sorted((data / "images" / "test").glob("*.png"))[:n]
    for img in images:
        r = model.predict(str(img), imgsz=hw, conf=0.25, iou=0.7, device="cpu", verbose=False)[0]
        dets = []
        for i in range(len(r.boxes)):
            # Masks come at the network input size; back to the source image as Ultralytics
            # does for display (letterbox padding cut, bilinear resize, > 0.5).
            m = r.masks.data[i].cpu().numpy()[..., None]
            m = ops.scale_image(m, r.orig_shape)[..., 0] > 0.5
            name = f"{img.stem}_mask{i}.png"
            cv2.imwrite(str(out / name), (m * 255).astype(np.uint8))
            dets.append({
                "score": float(r.boxes.conf[i]),
                "class": int(r.boxes.cls[i]),
                "bbox_px": [float(v) for v in r.boxes.xyxy[i]],
                "mask_area_px": int(m.sum()),
                "mask_png": name,
            })
        shutil.copyfile(img, out / img.name)
        # The aligned depth too, so that the whole pipeline can be run on the fixture.
        shutil.copyfile(data / "depth" / "test" / img.name, out / f"{img.stem}_depth.png")
        (out / (img.stem + ".json")).write_text(json.dumps({"image": img.name, "detections": dets},
                                                           indent=1) + "\n")
        print(f"fixture {img.name}: {len(dets)} detections")

if __name__ == "__main__":
    main()
