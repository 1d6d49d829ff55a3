#!/usr/bin/env bash
# Dependency direction (ARCHITECTURE.md, CODE_STYLE.md): dataset <- metrics, datagen; metrics <-
# train <- eval <- benchmarks <- site; the network (phasebench-hub: object_store, tokio) only under the CLI.
# Reads `cargo tree` (normal and build dependencies, not dev) and fails if a crate depends on
# something it must not. rerun keeps its layering with exactly such a check.
set -euo pipefail
cd "$(dirname "$0")/.."

fail=0
tree() { cargo tree --locked -p "$1" -e normal,build --prefix none --format '{p}' 2>/dev/null | awk '{print $1}' | sort -u; }

# check CRATE REGEX WHY: fails if any dependency of CRATE matches the (extended) REGEX.
check() {
  local crate=$1 pattern=$2 why=$3 deps bad
  deps=$(tree "$crate")
  if [ -z "$deps" ]; then
    echo "layering: cargo tree printed nothing for $crate" >&2; fail=1; return
  fi
  bad=$(grep -E "^($pattern)\$" <<<"$deps" || true)
  if [ -n "$bad" ]; then
    echo "layering: $crate must not depend on: $(tr '\n' ' ' <<<"$bad")($why)" >&2
    fail=1
  fi
}

heavy='burn|burn-[a-z0-9-]+|wgpu|wgpu-[a-z0-9-]+|rapier3d|rapier3d-[a-z0-9-]+'
network='phasebench-hub|object_store|tokio|reqwest|hyper|rustls|aws-lc-rs|aws-lc-sys'
check phasebench-dataset "$heavy|$network|rerun|re_[a-z0-9_]+|phasebench-(datagen|train|viz|eval|benchmarks|site)" \
  "the format crate stays light: no GPU, physics, learning, viewer or network, no other phasebench crate"
check phasebench-metrics "$heavy|$network|rerun|re_[a-z0-9_]+|phasebench-(hub|datagen|train|viz|eval|benchmarks|site)" \
  "the shared rules stand below everything that uses them: the dataset format and nothing else"
check phasebench-hub "$heavy|rerun|re_[a-z0-9_]+|phasebench-(datagen|train|viz|eval|benchmarks|site)" \
  "publishing moves files; it does not simulate, train or visualize"
check phasebench-datagen "burn|burn-[a-z0-9-]+|$network|phasebench-(train|eval|benchmarks|site)" \
  "the simulator knows nothing of learning, evaluation or the network"
check phasebench-train "wgpu|rapier3d|rapier3d-[a-z0-9-]+|$network|phasebench-(datagen|viz|eval|benchmarks|site)" \
  "training reads datasets; it does not simulate or download"
check phasebench-viz "$heavy|phasebench-hub|object_store|phasebench-(datagen|train|eval|benchmarks|site)" \
  "visualization reads datasets and logs; it does not simulate, render, train or download"
check phasebench-eval "phasebench-hub|object_store|phasebench-(benchmarks|site)" \
  "evaluation does not know the suites built on it, nor the network"
# polars (leaderboard aggregation) brings tokio as its async runtime, but no network client
# since it is built without its parquet/streaming features (#22): those brought a second
# object_store and reqwest.
client='phasebench-hub|object_store|reqwest|hyper|rustls|aws-lc-rs|aws-lc-sys'
check phasebench-benchmarks "phasebench-site|$client" "results do not know how they are displayed; they are read from local files"
check phasebench-site "$client" "the site is rendered from local files; it does not publish or download"

# Self-test: the check must see dependencies we know are there, or it proves nothing.
if ! tree phasebench-dataset | grep -qx 'arrow'; then
  echo "layering: self-test failed: cargo tree does not show arrow under phasebench-dataset" >&2
  fail=1
fi
if ! tree phasebench-hub | grep -qx 'object_store'; then
  echo "layering: self-test failed: cargo tree does not show object_store under phasebench-hub" >&2
  fail=1
fi

if [ "$fail" -ne 0 ]; then exit 1; fi
echo "layering: ok (dataset has no burn/wgpu/rapier3d/network; only the CLI reaches the network; dependencies point one way)"
