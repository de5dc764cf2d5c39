#!/bin/sh
# The system packages the test suite drives besides its Python packages: Debian's chromium
# (the capture page's browser tests, through Playwright), a C compiler (the compiled
# CasADi functions) and urdfdom's check_urdf (liburdfdom-tools: the exported URDF checked as
# ROS and MoveIt parse it). Installs what is missing with apt-get (as root, or through sudo).
set -e
missing=""
command -v chromium >/dev/null 2>&1 || missing="$missing chromium"
command -v cc >/dev/null 2>&1 || command -v gcc >/dev/null 2>&1 || missing="$missing gcc"
command -v check_urdf >/dev/null 2>&1 || missing="$missing liburdfdom-tools"
[ -z "$missing" ] && exit 0
if [ "$(id -u)" -eq 0 ]; then as_root=""; else as_root="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$as_root apt-get install -y $missing || { $as_root apt-get update && $as_root apt-get install -y $missing; }
