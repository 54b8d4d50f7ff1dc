"""Trains the paper's neural-network inverse of P_m (eq 23, Fig. 5) offline.

The network is the paper's three-layer back-propagation model: inputs the arc's
tip (x_m, y_m) at l = 1 and its link count m, one hidden layer of tanh units,
outputs alpha and theta_rm (as cos/sin: an output cannot jump where the angle
wraps). The grid is the paper's: m = 2..n, alpha = -1:0.01:0.99, theta_rm over
[0, 2 pi) (5 degree steps). At alpha = -1 the chord is zero and theta_rm has no
value, so that row is kept once (theta_rm = 0) instead of 72 times with
contradicting targets.

scikit-learn's MLPRegressor trains it (Adam, a fixed seed, one BLAS thread so
the run repeats). The file format, and the hash that the IK checks, are in
docs/nn-weights.md.

    python tools/nn-train/train.py --links 6 --hidden 64 --out ik/nn/vsrp-nn-n6.json
"""

import argparse
import hashlib
import json
import os
import struct
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import sklearn  # noqa: E402
from sklearn.neural_network import MLPRegressor  # noqa: E402

FORMAT = "polyarm-vsrp-nn/1"
INPUTS = ["x_m/l", "y_m/l", "m"]
OUTPUTS = ["alpha", "cos_theta_rm", "sin_theta_rm"]


def chord(m, alpha):
    """r_m / l = sin(u) / sin(u/m), u = (1 - alpha) pi / 2 (eq 26 corrected)."""
    u = (1.0 - alpha) * np.pi / 2.0
    safe = np.where(u == 0.0, 1.0, u)
    return np.where(u == 0.0, m, np.sin(safe) / np.sin(safe / m))


def grid(links, alphas, thetas, drop_closed):
    xs, ys = [], []
    for m in range(2, links + 1):
        a, t = np.meshgrid(alphas, thetas, indexing="ij")
        a, t = a.ravel(), t.ravel()
        if drop_closed:
            keep = ~((a == -1.0) & (t != 0.0))
            a, t = a[keep], t[keep]
        r = chord(m, a)
        xs.append(np.stack([r * np.cos(t), r * np.sin(t), np.full_like(a, m)], 1))
        ys.append(np.stack([a, np.cos(t), np.sin(t)], 1))
    return np.concatenate(xs), np.concatenate(ys)


def digest(min_m, max_m, hidden, arrays):
    h = hashlib.sha256(FORMAT.encode())
    for v in (min_m, max_m, hidden):
        h.update(struct.pack("<Q", v))
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    return h.hexdigest()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--links", type=int, required=True, help="n: trains m = 2..n")
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--epochs", type=int, default=300)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--theta-step-deg", type=float, default=5.0)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    if args.links < 2 or args.hidden < 1 or args.epochs < 1:
        sys.exit("train.py: --links >= 2, --hidden >= 1, --epochs >= 1")

    alphas = np.round(np.arange(-100, 100) / 100.0, 2)  # -1:0.01:0.99
    thetas = np.deg2rad(np.arange(0.0, 360.0, args.theta_step_deg))
    x, y = grid(args.links, alphas, thetas, drop_closed=True)
    shift, scale = x.mean(0), x.std(0)
    scale[scale == 0.0] = 1.0
    net = MLPRegressor(
        hidden_layer_sizes=(args.hidden,),
        activation="tanh",
        solver="adam",
        batch_size=256,
        learning_rate_init=1e-3,
        max_iter=args.epochs,
        tol=0.0,
        n_iter_no_change=args.epochs + 1,
        random_state=args.seed,
    )
    started = time.time()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "did not converge": we train a fixed number of epochs
        net.fit((x - shift) / scale, y)
    seconds = time.time() - started

    w1 = net.coefs_[0].T  # hidden x 3
    b1 = net.intercepts_[0]
    w2 = net.coefs_[1].T  # 3 x hidden
    b2 = net.intercepts_[1]
    # A few samples and sklearn's own predictions, so that the Rust inference
    # can be checked against the library that trained the network.
    rng = np.random.default_rng(args.seed)
    pick = rng.choice(len(x), size=16, replace=False)
    check_in = x[pick]
    check_out = net.predict((check_in - shift) / scale)
    doc = {
        "format": FORMAT,
        "min_arc_links": 2,
        "max_arc_links": args.links,
        "hidden": args.hidden,
        "activation": "tanh",
        "inputs": INPUTS,
        "outputs": OUTPUTS,
        "input_shift": shift.tolist(),
        "input_scale": scale.tolist(),
        "w1": w1.tolist(),
        "b1": b1.tolist(),
        "w2": w2.tolist(),
        "b2": b2.tolist(),
        "sha256": digest(2, args.links, args.hidden, [shift, scale, w1, b1, w2, b2]),
        "training": {
            "script": "tools/nn-train/train.py",
            "library": f"scikit-learn {sklearn.__version__} MLPRegressor, numpy {np.__version__}",
            "solver": "adam, batch 256, learning rate 1e-3",
            "epochs": args.epochs,
            "seed": args.seed,
            "grid": f"m = 2..{args.links}, alpha = -1:0.01:0.99, theta_rm = 0:{args.theta_step_deg}deg:360deg, l = 1",
            "samples": int(len(x)),
            "final_loss": float(net.loss_),
            "seconds": round(seconds, 1),
            "check_inputs": check_in.tolist(),
            "check_outputs": check_out.tolist(),
        },
    }
    with open(args.out, "w") as f:
        json.dump(doc, f, indent=1)
        f.write("\n")
    print(f"{args.out}: n = {args.links}, {args.hidden} hidden, {len(x)} samples, "
          f"loss {net.loss_:.3g}, {seconds:.0f} s, sha256 {doc['sha256'][:12]}")


if __name__ == "__main__":
    main()
