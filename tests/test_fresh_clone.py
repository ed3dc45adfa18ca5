"""A fresh clone's first run of ``./dev``: the install step in a new virtual environment
(packages from pip's local cache where it has them), timed line by line as a new user
would see it (issue 27). Slow: the install takes 1-3 minutes."""

import os
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs git and the repository")
def test_fresh_clone_speaks_within_2_s_and_never_10_s_silent_without_packaging_warnings(tmp_path):
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHONPATH"))}
    env["PYTHON"] = sys.executable if sys.prefix == sys.base_prefix else str(Path(sys.base_prefix) / "bin" / "python3")
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if ".venv" not in p)
    start = time.monotonic()
    proc = subprocess.Popen(["./dev", "main", "--help"], cwd=clone, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[tuple[float, str]] = []

    def read():
        for line in proc.stdout:
            lines.append((time.monotonic() - start, line.rstrip("\n")))

    reader = threading.Thread(target=read)
    reader.start()
    proc.wait(timeout=900)
    reader.join()
    end = time.monotonic() - start
    transcript = "\n".join(f"{t:6.1f} s  {text}" for t, text in lines)
    print(transcript)
    assert proc.returncode == 0, transcript
    times = [t for t, _ in lines] + [end]
    assert times[0] < 2.0, f"first line after {times[0]:.1f} s\n{transcript}"
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert max(gaps) < 10.0, f"{max(gaps):.1f} s without output\n{transcript}"
    assert any("usage: dmocc study" in text for _, text in lines), transcript
    assert not [text for _, text in lines if "warning" in text.lower()], transcript
    # pip's log: no warning about the project's packaging (setuptools' notice that an
    # editable install is one is information about editable installs, not about this project)
    log = (clone / ".venv" / "install.log").read_text()
    warnings = [line for line in log.splitlines() if "BuildBackendWarning" in line and "Editable installation" not in line]
    assert not warnings, "\n".join(warnings)
