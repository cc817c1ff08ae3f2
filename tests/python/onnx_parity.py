"""Runs an exported ONNX policy in onnxruntime on the observations of a JSON file and compares
with the outputs and greedy actions fulcrum computed for them; checks the safetensors export of
the same params by a forward pass in numpy over the tensors the safetensors package's own reader
loads. Prints {"n", "max_abs_diff", "action_mismatches",
"safetensors_max_abs_diff", "outputs"} as JSON."""
import json
import sys

import numpy as np
import onnxruntime as ort
from safetensors.numpy import load_file

model, cases_path, safetensors_path = sys.argv[1:4]
cases = json.load(open(cases_path))
obs = np.array(cases["obs"], dtype=np.float32)
expected = np.array(cases["outputs"], dtype=np.float32)
session = ort.InferenceSession(model, providers=["CPUExecutionProvider"])
names = [o.name for o in session.get_outputs()]
out, action = session.run(None, {"obs": obs})

# The safetensors package's reader: it refuses a file whose header, offsets or dtypes are not
# the format's.
tensors = load_file(safetensors_path)
header = tensors.keys()


def tensor(name):
    t = tensors[name]
    assert t.dtype == np.float32, f"{name}: {t.dtype}"
    return t


layers = sorted(
    {k.rsplit(".", 1)[0] for k in header if k.startswith("trunk.")},
    key=lambda k: int(k.split(".")[1]),
) + sorted(
    {k.rsplit(".", 1)[0] for k in header if k.startswith("head.0.")},
    key=lambda k: int(k.split(".")[2]),
)
x = obs
for i, name in enumerate(layers):
    x = x @ tensor(name + ".weight").T + tensor(name + ".bias")
    if i + 1 < len(layers):
        x = np.maximum(x, 0.0)
if cases["dueling"]:
    x = x[:, :1] + x[:, 1:] - x[:, 1:].mean(axis=1, keepdims=True)

print(
    json.dumps(
        {
            "n": int(obs.shape[0]),
            "outputs": names,
            "max_abs_diff": float(np.abs(out - expected).max()),
            "action_mismatches": int((action != np.array(cases["actions"])).sum()),
            "safetensors_max_abs_diff": float(np.abs(x - expected).max()),
        }
    )
)
