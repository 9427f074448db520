#!/bin/sh
# Groups libFuzzer artifacts (crash-*, oom-*, timeout-*) by what went wrong: replays each
# through the libFuzzer binary and prints one line per distinct signature, with a count and
# the smallest input, so a campaign's hundreds of artifacts become a handful of bugs.
#
#   tests/fuzz/triage.sh build-fuzz-clang/tests/fuzz/fuzz_episode_set /tmp/fz/es/
#
# Signature: the sanitizer or fuzz-oracle headline and the first three frames in endocp's code
# or libhdf5 (endocp::fuzz:: frames mean the recipe builder, not a reader, went wrong).
set -eu
binary=$1
shift
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for dir in "$@"; do
  for f in "$dir"/crash-* "$dir"/oom-* "$dir"/timeout-* "$dir"/leak-*; do
    [ -f "$f" ] || continue
    out=$(LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$(cd "$(dirname "$0")" && pwd)/lsan.supp} "$binary" -runs=1 -rss_limit_mb=1024 -malloc_limit_mb=1024 -timeout=10 "$f" 2>&1 || true)
    head=$(printf '%s\n' "$out" | grep -m1 -aoE 'FINDING: [^/]*|ERROR: (AddressSanitizer|LeakSanitizer|libFuzzer): [A-Za-z -]+|runtime error: [^/]*|out-of-memory \(malloc\([0-9]+\)\)|ERROR: libFuzzer: timeout' ||
           echo "does not reproduce")
    frames=$(printf '%s\n' "$out" | grep -aE '^ +#[0-9]+ ' | grep -aE 'endocp::|libhdf5' |
             grep -avE 'ExpectCleanOutcome|RunReaders|LLVMFuzzerTestOneInput' | head -3 |
             sed -E 's/\(anonymous namespace\)/anon/g; s/.* in ([^ (]+).*/\1/; s/ .*//' | tr '\n' ' ')
    size=$(wc -c < "$f")
    printf '%s | %s\t%s\t%s\n' "$head" "$frames" "$size" "$f" >> "$tmp/all"
  done
done
[ -f "$tmp/all" ] || { echo "no artifacts"; exit 0; }
sort -t '	' -k1,1 -k2,2n "$tmp/all" |
  awk -F '\t' '{ if ($1 != sig) { if (sig != "") printf "%5d  %s\n       smallest: %s (%s bytes)\n", n, sig, best, bsize; sig = $1; n = 0; best = $3; bsize = $2 } n++ }
               END { printf "%5d  %s\n       smallest: %s (%s bytes)\n", n, sig, best, bsize }'
