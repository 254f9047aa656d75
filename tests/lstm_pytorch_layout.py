"""Writes an LSTM model file in PyTorch's nn.LSTM / nn.Linear layout with random weights
(the state_dict names and shapes PyTorch's `safetensors.torch.save_file` produces) plus the
normalisation tensors whiskerd expects, and a reference output computed with numpy from
PyTorch's documented LSTM equations (gate order i, f, g, o; both biases; zero initial
state; the output layer on the last step).

usage: python3 lstm_pytorch_layout.py MODEL.safetensors REFERENCE.json
"""
import json
import sys

import numpy as np
from safetensors.numpy import save_file

IN, H, OUT, SEQ = 20, 16, 3, 5


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def main(model_path, ref_path):
    rng = np.random.default_rng(20240607)
    k = 1.0 / np.sqrt(H)
    u = lambda *shape: rng.uniform(-k, k, size=shape).astype(np.float32)
    t = {
        "lstm.weight_ih_l0": u(4 * H, IN),
        "lstm.weight_hh_l0": u(4 * H, H),
        "lstm.bias_ih_l0": u(4 * H),
        "lstm.bias_hh_l0": u(4 * H),
        "lstm.weight_ih_l1": u(4 * H, H),
        "lstm.weight_hh_l1": u(4 * H, H),
        "lstm.bias_ih_l1": u(4 * H),
        "lstm.bias_hh_l1": u(4 * H),
        "fc.weight": u(OUT, H),
        "fc.bias": u(OUT),
        "norm.input_mean": rng.normal(0.0, 2.0, IN).astype(np.float32),
        "norm.input_std": rng.uniform(0.5, 3.0, IN).astype(np.float32),
        "norm.output_mean": rng.normal(0.0, 1.0, OUT).astype(np.float32),
        "norm.output_std": rng.uniform(0.5, 2.5, OUT).astype(np.float32),
    }
    # The measurement noise as a training script may store it: the per-axis validation
    # residual variance in the metadata (no noise tensor).
    metadata = {
        "input_size": str(IN),
        "hidden_size": str(H),
        "num_layers": "2",
        "output_size": str(OUT),
        "seq_len": str(SEQ),
        "val_residual_var_v_air_b": "0.09,0.04,0.16",
        "framework": "numpy reference of torch.nn.LSTM",
    }
    save_file(t, model_path, metadata=metadata)

    cases = []
    for _ in range(8):
        x = rng.normal(t["norm.input_mean"], 2.0 * t["norm.input_std"], size=(SEQ, IN))
        xn = ((x.astype(np.float32) - t["norm.input_mean"]) / t["norm.input_std"]).astype(np.float64)
        inp = xn
        for layer in range(2):
            w_ih = t[f"lstm.weight_ih_l{layer}"].astype(np.float64)
            w_hh = t[f"lstm.weight_hh_l{layer}"].astype(np.float64)
            b = t[f"lstm.bias_ih_l{layer}"].astype(np.float64) + t[f"lstm.bias_hh_l{layer}"].astype(np.float64)
            h = np.zeros(H)
            c = np.zeros(H)
            outs = []
            for step in range(SEQ):
                z = w_ih @ inp[step] + w_hh @ h + b
                i, f, g, o = sigmoid(z[:H]), sigmoid(z[H:2 * H]), np.tanh(z[2 * H:3 * H]), sigmoid(z[3 * H:])
                c = f * c + i * g
                h = o * np.tanh(c)
                outs.append(h)
            inp = np.array(outs)
        y_n = t["fc.weight"].astype(np.float64) @ inp[-1] + t["fc.bias"].astype(np.float64)
        y = y_n * t["norm.output_std"] + t["norm.output_mean"]
        cases.append({"x": x.tolist(), "y": y.tolist()})
    with open(ref_path, "w") as fh:
        json.dump({"sigma": [0.3, 0.2, 0.4], "cases": cases}, fh)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
