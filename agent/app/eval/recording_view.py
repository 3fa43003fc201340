"""A picture of a recorded run as a viewer shows it: the last camera frame with its text boxes (the matched sign
green, as on /camera/annotations) beside the run's top-down map. Used for the README's figure:

    python -m agent.app.eval.recording_view RUN_DIR --out docs/recording-view.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from agent.app.record_run import RECORDING_NAME
from agent.app.recording import read_recording

MATCHED_BGR = (0, 255, 0)
OTHER_BGR = (0, 140, 255)


def recording_view(run_dir: Path) -> np.ndarray:
    frames: dict[int, np.ndarray] = {}
    detections: dict[int, dict] = {}
    for topic, ns, msg in read_recording(run_dir / RECORDING_NAME):
        if topic == "/camera/image/compressed":
            frames[ns] = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
        elif topic == "/gope/detections":
            detections[ns] = json.loads(msg.data)
    if not frames:
        raise SystemExit(f"{run_dir / RECORDING_NAME}: no camera frames recorded")
    ns = max(frames)
    image = frames[ns].copy()
    found = detections.get(ns, {"boxes": [], "labels": [], "matched": None})
    for i, (box, label) in enumerate(zip(found["boxes"], found["labels"])):
        color = MATCHED_BGR if i == found["matched"] else OTHER_BGR
        cv2.polylines(image, [np.round(np.array(box)).astype(np.int32)], True, color, 2)
        x, y = np.array(box).min(axis=0)
        cv2.putText(image, label, (int(x), max(12, int(y) - 4)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, color, 1,
                    cv2.LINE_AA)
    cv2.putText(image, f"/camera/image/compressed  t = {ns / 1e9:.2f} s", (8, image.shape[0] - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    top_down = cv2.imread(str(run_dir / "map.png"))
    if top_down is None:
        return image
    scale = image.shape[0] / top_down.shape[0]
    top_down = cv2.resize(top_down, (round(top_down.shape[1] * scale), image.shape[0]))
    return np.hstack([image, top_down])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run folder with run.mcap and map.png")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    cv2.imwrite(str(args.out), recording_view(args.run_dir))
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
