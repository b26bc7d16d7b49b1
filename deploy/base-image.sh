#!/bin/sh
# A Debian bookworm base image for deploy/Dockerfile where no registry is reachable:
# debootstrap a minimal rootfs with python3 and python3-venv, put the host's CA bundle in it
# (pip inside the build verifies the package index with it), `docker import` it.
# Prints the image tag (swarmsense-base:<key>). The key hashes this script and the CA bundle;
# the rootfs tarball is cached in $SWARM_CACHE (default /var/cache/swarmsense), so the next
# run only imports it (~3 s) or finds the image already there.
#   usage: deploy/base-image.sh [MIRROR]     (needs root, debootstrap and a running dockerd)
set -eu
mirror="${1:-http://deb.debian.org/debian}"
docker="${DOCKER:-docker}"
ca="${SWARM_CA_BUNDLE:-/etc/ssl/certs/ca-certificates.crt}"
cache="${SWARM_CACHE:-/var/cache/swarmsense}"
key="$(cat "$0" "$ca" | sha256sum | cut -c1-12)"
tag="swarmsense-base:$key"
if "$docker" image inspect "$tag" >/dev/null 2>&1; then
  echo "$tag"; exit 0
fi
tarball="$cache/base-$key.tar"
if [ ! -f "$tarball" ]; then
  mkdir -p "$cache"
  root="$(mktemp -d "$cache/rootfs.XXXXXX")"
  trap 'rm -rf "$root"' EXIT
  echo "base-image: debootstrap bookworm into $root (about a minute)" >&2
  debootstrap --variant=minbase --include=python3,python3-venv,python3-pip bookworm "$root" "$mirror" >&2
  mkdir -p "$root/etc/ssl/certs"
  cp "$ca" "$root/etc/ssl/certs/ca-certificates.crt"
  rm -rf "$root"/var/cache/apt/archives/*.deb "$root"/var/lib/apt/lists/*
  tar -C "$root" -cf "$tarball.part" .
  mv "$tarball.part" "$tarball"
fi
echo "base-image: docker import $tarball" >&2
"$docker" import "$tarball" "$tag" >/dev/null
echo "$tag"
