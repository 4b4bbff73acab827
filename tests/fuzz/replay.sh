#!/bin/bash
# replay.sh — re-run the fuzz regressions and seed corpora through plain replay builds
# of the harnesses, for the main test suite. Compiles nothing itself.
#
#   tests/fuzz/replay.sh PROGRAM [NAME]
#   tests/fuzz/replay.sh BIN_DIR
#
# PROGRAM is a harness tests/fuzz/fuzz_NAME.c compiled WITHOUT -DTRACKCAL_LIBFUZZER by
# the normal compiler and linked with the project libraries: fuzz_common.h then gives it
# a main() that feeds every file named on its command line (directories: every file in
# them) to LLVMFuzzerTestOneInput once. NAME defaults to PROGRAM's base name without
# "fuzz_". The replay reads tests/fuzz/regressions/NAME/ and tests/fuzz/corpus/NAME/
# (either may be missing). With BIN_DIR, every fuzz_* program in it is replayed.
#
# Exit status: nonzero if any replay failed (an invariant abort, or a sanitizer report
# when the main build uses -DTRACKCAL_SANITIZE=ON, which is where leaks and UB found by
# the fuzzers are seen; a plain build only catches crashes and invariant violations).
# The CMake wiring (tests/CMakeLists.txt) is one ctest per harness; see tests/fuzz/README.md.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)

replay_one() {
    local prog=$1 name=${2:-}
    [ -n "$name" ] || { name=$(basename "$prog"); name=${name#fuzz_}; }
    if [ ! -x "$prog" ]; then
        echo "replay.sh: $prog: not an executable" >&2
        return 2
    fi
    "$prog" "$here/regressions/$name" "$here/corpus/$name"
}

if [ $# -lt 1 ] || [ $# -gt 2 ]; then
    echo "usage: replay.sh PROGRAM [NAME] | replay.sh BIN_DIR" >&2
    exit 2
fi
if [ -d "$1" ]; then
    rc=0 n=0
    for p in "$1"/fuzz_*; do
        [ -x "$p" ] || continue
        n=$((n + 1))
        replay_one "$p" || { echo "replay.sh: $(basename "$p") FAILED" >&2; rc=1; }
    done
    [ $n -gt 0 ] || { echo "replay.sh: no fuzz_* program in $1" >&2; exit 2; }
    exit $rc
fi
replay_one "$@"
