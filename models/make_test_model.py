#!/usr/bin/env python3
"""Writes `tests/fixtures/tiny-3class-dynamic.onnx`: a YOLOv8-seg network with 3 classes, at
1/16 of YOLOv8n's width (so the file is small), random weights, exported by Ultralytics with
dynamic axes. The detector's tests use it to check that any class count and a model without a
fixed input size load and run. Offline tooling only; needs models/requirements.txt.
"""

import os
import shutil
from pathlib import Path

os.environ["YOLO_OFFLINE"] = "True"

REPO = Path(__file__).resolve().parent.parent


def main():
    import torch
    from ultralytics import YOLO

    torch.manual_seed(0)
    import ultralytics

    base = Path(ultralytics.__file__).parent / "cfg" / "models" / "v8" / "yolov8-seg.yaml"
    text = base.read_text().replace("nc: 80", "nc: 3")
    text = text.replace("  n: [0.33, 0.25, 1024]", "  n: [0.33, 0.0625, 1024]")
    work = Path("/tmp/avoharvest-tiny")
    work.mkdir(exist_ok=True)
    cfg = work / "yolov8n-seg.yaml"  # the 'n' in the name picks the scale
    cfg.write_text(text)
    model = YOLO(str(cfg))
    os.chdir(work)  # a model built from a yaml exports into the working directory
    onnx = Path(model.export(format="onnx", imgsz=320, dynamic=True, simplify=False, opset=17))
    dst = REPO / "tests" / "fixtures" / "tiny-3class-dynamic.onnx"
    shutil.copyfile(onnx, dst)
    print(f"{dst}: {dst.stat().st_size} bytes")


if __name__ == "__main__":
    main()
