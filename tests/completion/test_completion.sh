#!/bin/bash
# The bash completion script (tools/completion/endocp.bash) parses, completes a subcommand
# from a prefix, lists every subcommand, and completes a subcommand's options.
# Usage: test_completion.sh SCRIPT ENDOCP
set -u
script=$1 endocp=$2
bash -n "$script" || { echo "FAIL: bash -n $script"; exit 1; }

# Prints the completions of the words given, the last one being completed.
complete_words() {
  bash -c 'source "$1"; shift; COMP_WORDS=("$@"); COMP_CWORD=$(($# - 1)); _endocp
           printf "%s\n" "${COMPREPLY[@]}"' _ "$script" "$@"
}
fail=0
expect() {
  local want=$1
  shift
  local got
  got=$(complete_words "$@" | tr '\n' ' ' | sed 's/ $//')
  if [[ $got != "$want" ]]; then
    echo "FAIL: completing '$*': expected '$want', got '$got'"
    fail=1
  fi
}
expect "simulate" "$endocp" si
expect "reproduce" "$endocp" --config x.toml rep
# An empty word lists the subcommands (commands added later may follow).
all=" $(complete_words "$endocp" "" | tr '\n' ' ')"
for c in simulate train bench calibrate reproduce verify merge plot; do
  [[ $all == *" $c "* ]] || { echo "FAIL: '$c' missing from the subcommands:$all"; fail=1; }
done
[[ $all != *" --"* ]] || { echo "FAIL: options offered as subcommands:$all"; fail=1; }
expect "--agents" "$endocp" simulate --episodes 3 --agen
expect "--python" "$endocp" reproduce --pyth
# Every subcommand completes --version (a sample of the options each has).
expect "--animation" "$endocp" plot run.h5 --animati
for c in simulate train bench calibrate reproduce verify merge plot; do expect "--version" "$endocp" "$c" --vers; done
[[ $fail == 0 ]] && echo "completion: OK"
exit $fail
