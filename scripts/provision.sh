# Sourced by scripts/test.sh and .ci/run: provisions what the tests need on a fresh machine
# with a Rust toolchain, and puts the test venv's python3 first on PATH.
#
# - System tools: git, a C compiler, Mesa's EGL + llvmpipe (the CPU graphics adapter the
#   renderer uses without a GPU), ffmpeg (LeRobot datasets whose cameras are videos) and
#   Chromium (the site's browser test). Missing ones are installed with apt-get where this
#   user may; otherwise one line names them and the command that installs them, before
#   anything builds.
# - Python: a venv under the cache directory with the pinned packages of
#   scripts/test-requirements.txt, made once and remade when that file changes. Nothing is
#   installed into the system's Python.
venv="${PHASEBENCH_VENV:-$HOME/.cache/phasebench-venv}"

missing=()
command -v git >/dev/null || missing+=(git)
command -v cc >/dev/null || missing+=(gcc)
ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1 ' || missing+=(libegl1)
compgen -G '/usr/lib/*/dri/swrast_dri.so' >/dev/null \
  || compgen -G '/usr/lib/*/dri/llvmpipe_dri.so' >/dev/null || missing+=(libgl1-mesa-dri)
command -v ffmpeg >/dev/null || missing+=(ffmpeg)
if [ -z "${PHASEBENCH_CHROMIUM:-}" ]; then
  command -v chromium >/dev/null || command -v chromium-browser >/dev/null || missing+=(chromium)
fi
command -v python3 >/dev/null || missing+=(python3)
python3 -c 'import venv, ensurepip' 2>/dev/null || missing+=(python3-venv)
if [ "${#missing[@]}" -gt 0 ]; then
  sudo=()
  [ "$(id -u)" -eq 0 ] || sudo=(sudo -n)
  if command -v apt-get >/dev/null && { [ "${#sudo[@]}" -eq 0 ] || sudo -n true 2>/dev/null; }; then
    echo "== installing ${missing[*]} (apt-get)"
    "${sudo[@]}" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq "${missing[@]}"
  else
    echo "phasebench tests: the tests need ${missing[*]}; install them with: sudo apt-get install ${missing[*]}" >&2
    return 1 2>/dev/null || exit 1
  fi
fi

want="$(sha256sum scripts/test-requirements.txt | cut -d' ' -f1)"
if [ "$(cat "$venv/.requirements-sha256" 2>/dev/null)" != "$want" ]; then
  echo "== making the test venv $venv (scripts/test-requirements.txt)"
  python3 -m venv --clear "$venv"
  "$venv/bin/python3" -m pip install --quiet --disable-pip-version-check \
    -r scripts/test-requirements.txt
  echo "$want" > "$venv/.requirements-sha256"
fi
export PATH="$venv/bin:$PATH"
export VIRTUAL_ENV="$venv"

