#!/usr/bin/env bash
# Fails when the program $1 (linked against mapalign::client alone) loads PCL, OctoMap, FLANN or
# OpenMP: what the robot-side client library must not drag in.
set -euo pipefail
bin=$1
[ -x "$bin" ] || { echo "check_no_pcl: $bin is not an executable"; exit 1; }
libs=$(ldd "$bin")
if echo "$libs" | grep -E 'libpcl_|liboctomap|liboctomath|libflann|libgomp|libvtk' ; then
  echo "check_no_pcl: $bin loads the libraries above; mapalign::client must not depend on them"
  exit 1
fi
echo "check_no_pcl: $(echo "$libs" | wc -l) shared libraries, none of PCL, OctoMap, FLANN, OpenMP"
