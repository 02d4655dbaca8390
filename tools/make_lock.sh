#!/usr/bin/env bash
# Regenerate requirements-lock.txt: install requirements.txt into a throw-away venv and
# freeze it. Drops pip/setuptools (setuptools is pinned in requirements.txt) and the
# egg-info records that the ROS wheels carry inside them (not separate PyPI packages).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
python="${PYTHON:-python3}"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
"$python" -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install -q -r "$root/requirements.txt"
{
  echo "# Constraints: the full resolved set of requirements.txt (pip freeze of a fresh .venv)."
  echo "# Applied by 'make setup' as: pip install -r requirements.txt -c requirements-lock.txt"
  echo "# Regenerate with 'make lock' (tools/make_lock.sh) after changing requirements.txt."
  "$tmp/venv/bin/python" - <<'PY'
import importlib.metadata as md
import re

def norm(name):
    return re.sub(r"[-_.]+", "-", name).lower()

lines = []
for dist in md.distributions():
    name = dist.metadata["Name"]
    if str(getattr(dist, "_path", "")).endswith(".egg-info") or norm(name) in ("pip", "setuptools"):
        continue
    lines.append(f"{name}=={dist.version}")
print("\n".join(sorted(set(lines), key=str.lower)))
PY
} > "$root/requirements-lock.txt"
echo "make_lock: wrote $root/requirements-lock.txt"
