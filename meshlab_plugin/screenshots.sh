#!/bin/bash
# Reproduce docs/meshlab_gui_filters_menu.png, docs/meshlab_gui_parameters.png and
# docs/meshlab_gui_segmented.png: MeshLab 2020.09 under Xvfb (software OpenGL), our
# segmentation filter applied from Filters > Quality Measure and Computations.
#
# Usage (in the environment where meshlab_filters is installed, the bridge plugin
# installed with `meshlab-filters meshlab-plugin install`):
#   meshlab_plugin/screenshots.sh FRAME.ply OUT_DIR
# Needs (Debian 12): meshlab xvfb xdotool imagemagick dbus at-spi2-core python3-pyatspi.
#
# Menu entries, the dialog and its Apply button are found by name in the
# accessibility tree Qt publishes (AT-SPI), not at screen positions, and every
# step is checked (screenshots_gui.py): the script stops with a message instead
# of writing a picture of the wrong dialog or of a MeshLab warning.
set -euo pipefail
if [ $# -ne 2 ]; then echo "usage: $0 FRAME.ply OUT_DIR" >&2; exit 2; fi
frame=$1; out=$2
here=$(cd "$(dirname "$0")" && pwd)
missing=()
for tool in meshlab Xvfb xdotool import compare dbus-run-session; do
  command -v "$tool" >/dev/null 2>&1 || missing+=("$tool")
done
[ -x /usr/libexec/at-spi-bus-launcher ] || missing+=("at-spi-bus-launcher")
/usr/bin/python3 -c "import pyatspi" 2>/dev/null || missing+=("pyatspi")
if [ ${#missing[@]} -gt 0 ]; then
  echo "screenshots: missing ${missing[*]}; apt-get install meshlab xvfb xdotool imagemagick dbus at-spi2-core python3-pyatspi" >&2
  exit 2
fi
[ -f "$frame" ] || { echo "screenshots: expected a mesh file, found no file $frame" >&2; exit 2; }
python=${PYTHON:-python3}
menus=$(mktemp --suffix=.json)
trap 'rm -f "$menus"' EXIT
# which of our filters each Filters submenu must show (from the registry, as the plugin files them)
"$python" - "$menus" <<'PY' || { echo "screenshots: meshlab_filters is not importable by $python (activate its venv or set PYTHON)" >&2; exit 2; }
import json, sys
from meshlab_filters.meshlab.plugin_bridge import describe_filters, MESHLAB_MENU
menus = {}
for f in describe_filters():
    menus.setdefault(MESHLAB_MENU[f["filter_class"]], []).append(f["display_name"])
json.dump(menus, open(sys.argv[1], "w"), indent=1)
PY
mkdir -p "$out"
# the Python the plugin starts inside MeshLab: the same one (default: the one it was built with)
MESHLAB_FILTERS_PYTHON=${MESHLAB_FILTERS_PYTHON:-$(command -v "$python")}
export MESHLAB_FILTERS_PYTHON
dbus-run-session -- /usr/bin/python3 "$here/screenshots_gui.py" "$frame" "$out" "$menus"
