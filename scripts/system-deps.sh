#!/usr/bin/env bash
# Installs the system packages gspnr's tests and demo use, when missing: Graphviz (`dot`).
set -u
if command -v dot >/dev/null 2>&1; then exit 0; fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing graphviz (Debian package) for SVG/PNG rendering..." >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null 2>&1 || true
  apt-get install -y -qq graphviz >/dev/null 2>&1 || echo "warning: could not install graphviz" >&2
else
  echo "note: Graphviz 'dot' not found and cannot be installed here; SVG/PNG rendering tests are skipped" >&2
fi
exit 0
