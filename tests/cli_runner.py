"""Run the evo-design command line the way a user does (a subprocess), for the CLI tests."""
import subprocess
import sys


def run(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "evo_design.cli", *args], capture_output=True,
                          text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc
