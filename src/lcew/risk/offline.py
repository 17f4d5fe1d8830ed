"""Running the online :class:`~lcew.risk.warner.Warner` over a recording, frame by frame, for
the egos of its LC processes (what ``lcew-warn`` writes).

Output rows: ``frame_id, ego, warn, location, horizon, first_frame, pair_a, pair_b, direct,
source`` — one per ego and frame of its LC process.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from lcew.progress import StatusLine
from lcew.risk.warner import STATE_COLUMNS, Warner


def frame_blocks(events: pd.DataFrame, keep: int) -> list[tuple[int, int]]:
    """Contiguous frame ranges covering each process plus ``keep`` frames of history before it."""
    spans = sorted(zip(events["start_frame"] - keep, events["end_frame"]))
    blocks: list[list[int]] = []
    for lo, hi in spans:
        if blocks and lo <= blocks[-1][1] + 1:
            blocks[-1][1] = max(blocks[-1][1], hi)
        else:
            blocks.append([lo, hi])
    return [tuple(b) for b in blocks]


def warn_over_recording(
    tracks: pd.DataFrame, events: pd.DataFrame, warner: Warner, progress: bool = True
) -> pd.DataFrame:
    """``warner`` is used as a template: a fresh copy (same config and predictor) per block.
    One progress bar over every frame of every block (a status line every 30 s without it)."""
    import logging

    from tqdm import tqdm

    rows = []
    cfg, predictor = warner.cfg, warner.predictor
    keep = warner.history_frames
    blocks = {scene: frame_blocks(ev, keep) for scene, ev in events.groupby("scene")}
    total = sum(hi - max(lo, 1) + 1 for bl in blocks.values() for lo, hi in bl)
    bar = tqdm(total=total, desc="frames of the LC processes", disable=not progress, mininterval=2)
    status = StatusLine(logging.getLogger(__name__), every_s=30.0)
    done = 0
    for scene, ev in events.groupby("scene"):
        tr = tracks[tracks["scene"] == scene]
        tr = tr[tr["lane"] >= 0]
        by_frame = dict(tuple(tr.groupby("frame_id")))
        for lo, hi in blocks[scene]:
            live = Warner(cfg, predictor)  # history must be contiguous: fresh per block
            for f in range(max(lo, 1), hi + 1):
                bar.update(1)
                done += 1
                if not progress:
                    status("%d of %d frames (%.0f%%)", done, total, 100 * done / max(total, 1))
                states = by_frame.get(f)
                if states is None:
                    continue
                active = ev[(ev["start_frame"] <= f) & (ev["end_frame"] >= f)]["track_id"]
                out = live.step(states[list(STATE_COLUMNS)], egos=active.to_numpy())
                for ego, w in out.items():
                    rows.append(
                        {
                            "scene": scene,
                            "frame_id": f,
                            "ego": ego,
                            "warn": w.warn,
                            "location": w.location,
                            "horizon": w.horizon,
                            "first_frame": w.first_frame,
                            "pair_a": w.pair[0] if w.pair else np.nan,
                            "pair_b": w.pair[1] if w.pair else np.nan,
                            "direct": w.direct,
                            "source": w.source,
                        }
                    )
    bar.close()
    return pd.DataFrame(rows)
