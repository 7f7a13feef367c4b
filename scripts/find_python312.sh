#!/usr/bin/env bash
# Print the path of a CPython 3.12 interpreter, or explain what is missing.
# Order: $FTRC_PYTHON, python3.12 on PATH, pyenv's 3.12 versions.
set -u
is_312() { "$1" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 12) and sys.implementation.name == "cpython" else 1)' >/dev/null 2>&1; }
candidates=()
[[ -n ${FTRC_PYTHON:-} ]] && candidates+=("$FTRC_PYTHON")
command -v python3.12 >/dev/null 2>&1 && candidates+=("$(command -v python3.12)")
pyenv_root=${PYENV_ROOT:-$HOME/.pyenv}
command -v pyenv >/dev/null 2>&1 && pyenv_root=$(pyenv root 2>/dev/null || echo "$pyenv_root")
for dir in "$pyenv_root"/versions/3.12*; do
  [[ -x $dir/bin/python3.12 ]] && candidates+=("$dir/bin/python3.12")
done
for candidate in "${candidates[@]}"; do
  if is_312 "$candidate"; then
    # Resolve pyenv shims to the real interpreter so the venv does not depend on pyenv's state.
    "$candidate" -c 'import sys; print(sys.executable)'
    exit 0
  fi
done
{
  echo "error: CPython 3.12 not found (the ROS 2 Jazzy wheels need exactly 3.12)."
  echo "  looked at: \$FTRC_PYTHON (${FTRC_PYTHON:-unset}), python3.12 on PATH, $pyenv_root/versions/3.12*"
  echo "  install one (for example 'pyenv install 3.12') or set FTRC_PYTHON=/path/to/python3.12"
} >&2
exit 1
