"""Latency of an exported refine ONNX file in onnxruntime on the CPU (the edge target: 2 threads).

The speed target of RefineNet (at most 8 ms median for one 320 x 240 input with 2 intra-op threads) is
checked here, never in a timed unit test::

    python -m mirrorstereo.refine.bench runs/export/refine.onnx --size 320x240 --threads 2

Example:
    >>> import tempfile, pathlib
    >>> from mirrorstereo.refine.export import export_onnx
    >>> from mirrorstereo.refine.net import RefineNet
    >>> path = export_onnx(RefineNet(16.0, (4, 8, 8), (1,)), pathlib.Path(tempfile.mkdtemp()) / "r.onnx", (32, 24))
    >>> sorted(bench_onnx(path, size=(32, 24), repeats=3))
    ['median_s', 'p10_s', 'p90_s', 'repeats']
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from mirrorstereo.eval.bench import print_table, time_call


def bench_onnx(path: str | os.PathLike, size: tuple[int, int] = (320, 240), threads: int = 2, repeats: int = 200,
               warmup: int = 20, max_disparity_px: float = 64.0) -> dict[str, float]:
    """Median (and 10th / 90th percentile) wall time of one refine inference, seconds.

    Args:
        path: a refine ONNX file (static files must match ``size``).
        size: (w, h) of the input, px.
        threads: onnxruntime intra-op threads.
        repeats: timed runs; warmup: untimed runs first (onnxruntime allocates on the first ones).
        max_disparity_px: range of the random input disparities, px (the speed does not depend on it).
    """
    from mirrorstereo.refine.export import example_inputs, run_onnx, session

    sess = session(path, threads)
    names = tuple(i.name for i in sess.get_inputs())
    inputs = [t.numpy() for t in example_inputs(size, max_disparity_px, names=names)]
    return time_call(lambda: run_onnx(sess, *inputs), repeats, warmup)


def evaluate_onnx(path: str | os.PathLike, dataset, threads: int = 2) -> dict[str, float]:
    """Mean metrics of a refine ONNX file over a :class:`~mirrorstereo.refine.data.PairDataset`.

    Returns:
        epe, bad2 (refined, dense) and input_epe, input_bad2, init_epe, init_bad2 of the classical input,
        the same per-pair metrics as training validation (:func:`~mirrorstereo.refine.lightning.per_pair_metrics`),
        averaged over the pairs.
    """
    import numpy as np
    import torch

    from mirrorstereo.refine.export import run_onnx, session
    from mirrorstereo.refine.lightning import per_pair_metrics

    sess = session(path, threads)
    names = tuple(i.name for i in sess.get_inputs())
    rows = []
    for index in range(len(dataset)):
        sample = dataset[index]
        batch = type(sample)(*(t[None] for t in sample))
        refined = run_onnx(sess, *(t.numpy() for t in batch.inputs(names)))
        rows.append(per_pair_metrics(torch.from_numpy(refined[0, 0]), batch, 0))
    return {name: float(np.nanmean([row[name] for row in rows])) for name in rows[0]}


def _size(text: str) -> tuple[int, int]:
    width, _, height = text.lower().partition("x")
    return int(width), int(height)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mirrorstereo.refine.bench", description=__doc__.split("\n")[0])
    parser.add_argument("onnx", nargs="+", help="refine ONNX files to time")
    parser.add_argument("--size", type=_size, default=(320, 240), help="input size WxH (default 320x240)")
    parser.add_argument("--threads", type=int, default=2, help="onnxruntime intra-op threads (default 2)")
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args(argv)
    rows = [(f"{os.path.basename(p)} {args.size[0]}x{args.size[1]} {args.threads}t",
             bench_onnx(p, args.size, args.threads, args.repeats)) for p in args.onnx]
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
