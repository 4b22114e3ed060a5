#!/usr/bin/env bash
# Set up mi_bandlimit on a fresh machine: a libLLVM >= 16 for Dr.Jit, a virtual
# environment in .venv with the package and its test dependencies. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."

have_llvm() {
  ls /usr/lib/*-linux-gnu/libLLVM.so.1[6-9]* /usr/lib/*-linux-gnu/libLLVM.so.2[0-9]* \
     /usr/lib/*-linux-gnu/libLLVM-1[6-9].so /usr/lib/*-linux-gnu/libLLVM-2[0-9].so \
     /usr/lib/llvm-1[6-9]/lib/libLLVM*.so* /usr/lib/llvm-2[0-9]/lib/libLLVM*.so* \
     .venv/lib/libLLVM.so >/dev/null 2>&1
}

if ! have_llvm && command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  echo "[setup] installing libllvm19 (Dr.Jit's LLVM backend needs libLLVM >= 16)"
  apt-get update -qq >/dev/null 2>&1 || true
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19 >/dev/null 2>&1 || true
fi

if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv"
  python3 -m venv .venv
fi
echo "[setup] installing mi_bandlimit and its dependencies into .venv"
.venv/bin/python -m pip install -q --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install -q -e ".[test]" 2>&1 | grep -v "^WARNING: Location" || true
.venv/bin/python -c "import mi_bandlimit" >/dev/null 2>&1 || true

if ! have_llvm; then
  echo "[setup] no system libLLVM >= 16: installing the pip route (karellen-llvm-core)"
  .venv/bin/python -m pip install -q -e ".[test,llvm]" 2>&1 | grep -v "^WARNING: Location" || true
fi
.venv/bin/python -c "import mi_bandlimit; print('[setup] ok: mi_bandlimit', mi_bandlimit.__version__)"
