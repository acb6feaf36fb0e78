"""Plot env-steps/s against batch from committed throughput results.

  python -m benchmarks.plot_throughput benchmarks/results/throughput_jax_h100.json \
      --out benchmarks/results/throughput_h100.png
"""

import argparse
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", nargs="+", help="throughput JSON files")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    title, series, c_lines = [], {}, {}
    labels = {
        "evaluate": ("evoloco evaluate", "o-"),
        "mjx_step": ("plain mjx.step, same command", "s--"),
        "mjx_step_diverse": ("plain mjx.step, a command per world", "^--"),
    }
    for path in args.results:  # rows of several files merge into one line per series
        with open(path) as f:
            res = json.load(f)
        tag = f"MJX-{res['spec']['impl']}, {res['spec']['iterations']} iterations"
        for row in res["rows"]:
            for key in labels:
                if key in row:
                    series.setdefault((key, tag), {})[row["batch"]] = row[key]["env_steps_per_s"]
        if "c_mujoco" in res:
            c = res["c_mujoco"]
            c_lines[f"MuJoCo C, {c['threads']} host threads (batch {c['batch']})"] = c
        title.append(f"{res['device']}, {res['date'][:10]}")
    for (key, tag), points in sorted(series.items()):
        batch = sorted(points)
        label, style = labels[key]
        ax.plot(batch, [points[b] for b in batch], style, label=f"{label} ({tag})")
    for label, c in c_lines.items():
        ax.axhline(c["env_steps_per_s"], color="k", ls=":", label=label)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("batch (creatures in flight)")
    ax.set_ylabel("env-steps / s (1 env-step = 4 physics steps)")
    ax.set_title("; ".join(sorted(set(title))), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out)


if __name__ == "__main__":
    main()
