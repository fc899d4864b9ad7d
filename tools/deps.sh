#!/usr/bin/env bash
# Installs the Debian 12 packages handeyed needs to build, test and run.
# Idempotent: packages already present are left alone; apt-get update runs
# once, only when something is missing.
set -eu
PKGS=(
	build-essential pkg-config clang clang-format libclang-rt-14-dev
	libopencv-dev libeigen3-dev libceres-dev
	liblcm-dev liblcm-bin liblcm-java libjchart2d-java libglib2.0-dev default-jdk-headless
	check libsubunit-dev
	libusb-1.0-0-dev libhidapi-dev libsystemd-dev systemd
	libinih-dev libpcap-dev libturbojpeg0-dev libjpeg62-turbo-dev
	umockdev libumockdev-dev
	python3-numpy python3-opencv
	iproute2 tcpdump valgrind
	man-db groff-base
	chromium fonts-dejavu-core
)
missing=()
for p in "${PKGS[@]}"; do
	dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
	echo "deps: all ${#PKGS[@]} packages present"
	exit 0
fi
SUDO=
[ "$(id -u)" -eq 0 ] || SUDO=sudo
echo "deps: installing ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
