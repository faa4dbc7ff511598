"""numpy's side of tests/npz.rs. Usage: npz_peer.py write OUT_DIR | read FILE...

`write` makes an `import npz` directory the way users export rollouts from their own
pipelines: `np.savez` (stored) and `np.savez_compressed` (deflated) archives, float32 and
float64, T×D and T×K×D hidden states, with and without `ee_pos` and `actions`, plus
`index.jsonl`. It prints one JSON line per file with every value it wrote (as float32, the
dtype safecast reads into), so the Rust side can compare exactly.

`read` opens each FILE with `np.load(allow_pickle=False)` and prints, per file, each array's
dtype, shape and values as JSON.
"""

import json
import sys
from pathlib import Path

import numpy as np


def cases():
    # (name, saver, dtype, hidden shape, with ee_pos and actions); one D, so that the files
    # also import as one dataset.
    yield "stored_f32_steps", np.savez, np.float32, (5, 4), True
    yield "deflated_f32_steps", np.savez_compressed, np.float32, (9, 4), False
    yield "stored_f64_tokens", np.savez, np.float64, (3, 2, 4), True
    yield "deflated_f64_tokens", np.savez_compressed, np.float64, (4, 3, 4), True
    # Long enough that deflate emits several blocks.
    yield "deflated_f32_long", np.savez_compressed, np.float32, (3000, 4), True


def write(out):
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    index = []
    for i, (name, saver, dtype, shape, sides) in enumerate(cases()):
        t = shape[0]
        arrays = {"hidden": rng.standard_normal(shape).astype(dtype)}
        if sides:
            arrays["ee_pos"] = rng.uniform(-1, 1, (t, 3)).astype(dtype)
            arrays["actions"] = rng.uniform(-1, 1, (t, 7)).astype(dtype)
        saver(out / f"{name}.npz", **arrays)
        index.append({
            "file": f"{name}.npz", "id": name, "task": "t", "label": ["success", "failure"][i % 2],
            "split": "src_train", "condition": "source",
        })
        line = {"file": f"{name}.npz", "shape": list(shape)}
        for k, v in arrays.items():
            line[k] = [float(x) for x in v.astype(np.float32).ravel()]
        print(json.dumps(line))
    (out / "index.jsonl").write_text("".join(json.dumps(e) + "\n" for e in index))


def read(files):
    for f in files:
        with np.load(f, allow_pickle=False) as z:
            line = {"file": f}
            for k in z.files:
                a = z[k]
                line[k] = {"dtype": str(a.dtype), "shape": list(a.shape),
                           "fortran": bool(a.flags.f_contiguous and a.ndim > 1 and not a.flags.c_contiguous),
                           "values": [float(x) for x in a.ravel()]}
            print(json.dumps(line))


if __name__ == "__main__":
    if sys.argv[1] == "write":
        write(Path(sys.argv[2]))
    else:
        read(sys.argv[2:])
