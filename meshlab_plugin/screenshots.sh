#!/bin/bash
# Reproduce docs/meshlab_gui_filters_menu.png, docs/meshlab_gui_parameters.png and
# docs/meshlab_gui_segmented.png: MeshLab 2020.09 under Xvfb (software OpenGL), our
# segmentation filter applied from Filters > Quality Measure and Computations.
# Needs: meshlab, the installed bridge plugin, xvfb, xdotool, imagemagick (import).
# Usage: meshlab_plugin/screenshots.sh FRAME.ply OUT_DIR   (coordinates fit a 1280x860 screen)
set -euo pipefail
frame=$1; out=$2; mkdir -p "$out"
Xvfb :77 -screen 0 1280x860x24 >/dev/null 2>&1 & xvfb=$!
trap 'kill $gui $xvfb 2>/dev/null || true' EXIT
sleep 2
export DISPLAY=:77 LIBGL_ALWAYS_SOFTWARE=1
meshlab "$frame" >/dev/null 2>&1 & gui=$!
sleep 10
xdotool windowsize "$(xdotool search --onlyvisible --name MeshLab | head -1)" 1280 860; sleep 1
xdotool mousemove 120 10 click 1; sleep 1                 # Filters
xdotool mousemove 250 261 click 1; sleep 1.5              # Quality Measure and Computations
import -window root "$out/meshlab_gui_filters_menu.png"
xdotool mousemove 700 697 click 1; sleep 2                # Segmentation: Hierarchical Skeleton-based
import -window root "$out/meshlab_gui_parameters.png"
xdotool mousemove 270 470 click 1; sleep 8                # Apply
import -window root "$out/meshlab_gui_segmented.png"
