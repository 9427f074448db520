# bash completion for endocp: subcommands, then the options of the subcommand given.
# Installed as share/bash-completion/completions/endocp. The lists come from the program's
# own --help (the endocp being completed, or the one on PATH), so they are always the
# options of that build. Needs nothing from the bash-completion package.

# The words of `endocp [CMD] --help` that name subcommands (no CMD) or long options.
_endocp_help_words() {
  local prog=$1 kind=$2
  shift 2
  "$prog" "$@" --help 2>/dev/null | {
    local line in_subcommands=0
    while IFS= read -r line; do
      if [[ $line == Subcommands: ]]; then
        in_subcommands=1
      elif [[ $line =~ ^[A-Z][A-Za-z\ ]*:$ ]]; then
        in_subcommands=0  # the next section heading
      fi
      if [[ $kind == subcommands && $in_subcommands == 1 && $line =~ ^\ \ ([a-z][a-z0-9-]*)\  ]]; then
        printf '%s\n' "${BASH_REMATCH[1]}"
      elif [[ $kind == options && $line =~ ^\ \ (-[a-zA-Z],)?(--[a-z0-9-]+) ]]; then
        printf '%s\n' "${BASH_REMATCH[2]}"
      fi
    done
  }
}

_endocp() {
  local cur=${COMP_WORDS[COMP_CWORD]}
  local prog=${COMP_WORDS[0]}
  command -v "$prog" >/dev/null 2>&1 || prog=endocp
  local commands command="" i
  commands=$(_endocp_help_words "$prog" subcommands)
  for ((i = 1; i < COMP_CWORD; i++)); do
    if [[ $'\n'$commands$'\n' == *$'\n'${COMP_WORDS[i]}$'\n'* ]]; then
      command=${COMP_WORDS[i]}
      break
    fi
  done
  COMPREPLY=()
  if [[ $cur == -* ]]; then
    local options
    if [[ -n $command ]]; then
      options=$(_endocp_help_words "$prog" options "$command")
    else
      options=$(_endocp_help_words "$prog" options)
    fi
    mapfile -t COMPREPLY < <(compgen -W "$options" -- "$cur")
  elif [[ -z $command ]]; then
    mapfile -t COMPREPLY < <(compgen -W "$commands" -- "$cur")
  else
    mapfile -t COMPREPLY < <(compgen -f -- "$cur")  # values: mostly files (--out, --config)
  fi
}
complete -o filenames -F _endocp endocp
