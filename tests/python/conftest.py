"""Shared fixtures: the CLI binary the Python results are compared with."""
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cli():
    """Run `crossnorm ARGS...` (CROSSNORM_BIN, default target/release/crossnorm, which
    scripts/test.sh builds first); returns the CompletedProcess."""
    binary = Path(os.environ.get("CROSSNORM_BIN", ROOT / "target" / "release" / "crossnorm"))
    assert binary.is_file(), f"{binary}: no crossnorm binary; run `cargo build --release` first"

    def run(*args, check=True):
        proc = subprocess.run([str(binary), *map(str, args)], capture_output=True, text=True)
        if check and proc.returncode != 0:
            raise AssertionError(f"crossnorm {' '.join(map(str, args))}: {proc.stderr}")
        return proc

    return run


def bits(a):
    """float64 values as their bit patterns, so equality is bit-for-bit (inf and NaN included)."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).view(np.uint64)


def read_summary(d):
    return json.loads((Path(d) / "summary.json").read_text())
