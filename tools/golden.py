"""Record or check a golden run: what a refactor must leave byte-identical.

    python tools/golden.py record golden.json     # before a change
    python tools/golden.py check golden.json      # after it: exit 1 and the differing keys if any

The run: `fino-twin generate` of a balanced mix (every action and label) with the FAILURE export, the
sha256 of every file it writes (the manifest's timings aside); `fino-twin recover --json` of four policies
on fixed seeds, and `fino-twin train-policy --json` of a few episodes, with their wall-clock fields removed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

TIMING_KEYS = {"seconds", "wall_s", "elapsed_s"}


def _strip_timings(value):
    """`value` without wall-clock fields, and with absolute paths cut to their file names (a checkout's
    location is not a result)."""
    if isinstance(value, dict):
        return {k: _strip_timings(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [_strip_timings(v) for v in value]
    if isinstance(value, str) and value.startswith("/"):
        return Path(value).name
    return value


def _cli(*args: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "policies.cli", *args], check=True, capture_output=True, text=True)
    return _strip_timings(json.loads(out.stdout.strip().splitlines()[-1]))


def _tree_hashes(root: Path) -> dict[str, str]:
    hashes = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        name = path.relative_to(root).as_posix()
        if name.endswith((".lock", "manifest.jsonl")):
            continue  # bookkeeping with wall-clock times; the episodes themselves are hashed
        hashes[name] = _content_hash(path)
    return hashes


def _content_hash(path: Path) -> str:
    """sha256 of a file's bytes; of a JSON file, of its content in key order without wall-clock fields (a
    bookkeeping file lists episodes in the order the workers finished them)."""
    if path.suffix != ".json":
        return hashlib.sha256(path.read_bytes()).hexdigest()
    content = _strip_timings(json.loads(path.read_text()))
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def golden_run(episodes: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        generated = _cli(
            "generate",
            "--out",
            str(data),
            "--episodes",
            str(episodes),
            "--mix",
            "balanced",
            "--seed",
            "7",
            "--workers",
            "2",
            "--format",
            "failure",
            "--json",
        )
        recover = _cli(
            "recover",
            "--compare",
            "open_loop,rule,oracle,learned",
            "--episodes",
            "3",
            "--seed",
            "3",
            "--workers",
            "2",
            "--no-progress",
            "--json",
        )
        policy_file = Path(tmp) / "learned.json"
        trained = _cli(
            "train-policy",
            "--out",
            str(policy_file),
            "--episodes",
            "4",
            "--seed",
            "5",
            "--workers",
            "2",
            "--no-progress",
            "--json",
        )
        trained.pop("out", None)
        return {
            "generate": {k: generated[k] for k in ("counts", "agreement", "errors")},
            "files": _tree_hashes(data),
            "recover": recover,
            "train_policy": trained,
            "learned_table": _content_hash(policy_file),
        }


def _differences(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b)) for d in _differences(a.get(k), b.get(k), f"{prefix}/{k}")]
    return [] if a == b else [f"{prefix}: {a!r} != {b!r}"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=("record", "check"))
    parser.add_argument("file", type=Path)
    parser.add_argument("--episodes", type=int, default=12, help="episodes generated")
    args = parser.parse_args()
    result = golden_run(args.episodes)
    if args.mode == "record":
        args.file.write_text(json.dumps(result, indent=1, sort_keys=True))
        print(f"recorded {len(result['files'])} files and {len(result['recover']['policies'])} policies")
        return 0
    differences = _differences(json.loads(args.file.read_text()), json.loads(json.dumps(result)))
    for line in differences[:40]:
        print(line)
    print("identical" if not differences else f"{len(differences)} differences")
    return int(bool(differences))


if __name__ == "__main__":
    sys.exit(main())
