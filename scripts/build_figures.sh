#!/usr/bin/env bash
# Prints the figures of a scripts/test.sh run: configure, build and test wall times, and from
# ninja's log the compile and link steps this build ran, their CPU-side total and the slowest ten.
#   bash scripts/build_figures.sh BUILD_DIR T_START T_CONFIGURED T_BUILT T_TESTED   (date +%s.%N)
set -euo pipefail
build=$1 t0=$2 t1=$3 t2=$4 t3=$5
awk -v t0="$t0" -v t1="$t1" -v t2="$t2" -v t3="$t3" -v since_ns="$(printf '%.0f' "$(echo "$t1 * 1000000000" | bc)")" '
  NR == 1 { next }
  # ninja log v5: start ms, end ms, output mtime ns, output, hash; only the steps of this build.
  $3 + 0 >= since_ns + 0 {
    s = ($2 - $1) / 1000.0
    if ($4 ~ /\.o$/) { compiles++; compile_s += s; slow[$4] = s } else { links++; link_s += s }
  }
  END {
    printf "\nfigures: configure %.0f s, build %.0f s, test %.0f s; total %.0f s wall\n", t1 - t0, t2 - t1, t3 - t2, t3 - t0
    printf "  build: %d compiles (%.0f s summed), %d links and other steps (%.0f s summed)\n", compiles, compile_s, links, link_s
    n = 0
    for (k in slow) order[++n] = k
    for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (slow[order[j]] > slow[order[i]]) { x = order[i]; order[i] = order[j]; order[j] = x }
    if (n > 0) print "  slowest compiles:"
    for (i = 1; i <= n && i <= 10; i++) printf "    %5.1f s  %s\n", slow[order[i]], order[i]
  }' "$build/.ninja_log"
