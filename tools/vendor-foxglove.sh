#!/usr/bin/env bash
# Refreshes vendor/foxglove from the registry's copy of foxglove VERSION and
# applies vendor/foxglove.patch (see vendor/README.md).
set -euo pipefail
cd "$(dirname "$0")/.."
version=${1:?usage: tools/vendor-foxglove.sh VERSION (e.g. 0.30.3)}
src=$(ls -d "${CARGO_HOME:-$HOME/.cargo}"/registry/src/*/foxglove-"$version" 2>/dev/null | head -1)
if [ -z "$src" ]; then
  echo "tools/vendor-foxglove.sh: foxglove $version is not in the registry cache: put foxglove = \"=$version\" in Cargo.toml without the patch and run cargo fetch" >&2
  exit 1
fi
rm -rf vendor/foxglove
cp -r "$src" vendor/foxglove
rm -f vendor/foxglove/.cargo_vcs_info.json vendor/foxglove/.cargo-ok
if ! (cd vendor/foxglove && patch -p1 --forward < ../foxglove.patch); then
  echo "tools/vendor-foxglove.sh: the patch does not apply to $version: port vendor/foxglove.patch by hand" >&2
  exit 1
fi
echo "vendor/foxglove is foxglove $version with vendor/foxglove.patch"
