"""``tdcontrol completion bash|zsh``: a shell completion script generated from the parser, so
that it knows every subcommand and option, those added later included."""

from __future__ import annotations

import argparse

from ._common import EXIT_OK, PROG, Command

SHELLS = ("bash", "zsh")


def _configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("shell", choices=SHELLS, help="the shell to complete in")


def _options(parser: argparse.ArgumentParser) -> list[str]:
    return sorted({s for a in parser._actions if a.help != argparse.SUPPRESS  # noqa: SLF001
                   for s in a.option_strings})


def _choices(parser: argparse.ArgumentParser) -> dict[str, list[str]]:
    """Option -> its fixed choices (``--controller``'s names...)."""
    return {s: [str(c) for c in a.choices] for a in parser._actions  # noqa: SLF001
            if a.choices and a.option_strings for s in a.option_strings}


def bash_script(parser: argparse.ArgumentParser, subparsers: dict) -> str:
    """A bash completion function for ``tdcontrol`` (``complete -F``)."""
    cases = []
    for name, sub in subparsers.items():
        values = [f'            {opt}) COMPREPLY=($(compgen -W "{" ".join(ch)}" -- "$cur")); '
                  f'return;;' for opt, ch in _choices(sub).items()]
        cases.append(f"        {name})\n          case \"$prev\" in\n" + "\n".join(values)
                     + f"\n          esac\n          opts=\"{' '.join(_options(sub))}\";;")
    return f"""# bash completion for {PROG}; enable with: eval "$({PROG} completion bash)"
_{PROG}() {{
    local cur prev cmd opts
    cur="${{COMP_WORDS[COMP_CWORD]}}"
    prev="${{COMP_WORDS[COMP_CWORD-1]}}"
    cmd="${{COMP_WORDS[1]}}"
    if [ "$COMP_CWORD" -eq 1 ]; then
        COMPREPLY=($(compgen -W "{' '.join(subparsers)} {' '.join(_options(parser))}" -- "$cur"))
        return
    fi
    case "$cmd" in
{chr(10).join(cases)}
        *) opts="";;
    esac
    if [[ "$cur" == -* ]]; then
        COMPREPLY=($(compgen -W "$opts" -- "$cur"))
    else
        COMPREPLY=($(compgen -f -- "$cur"))
    fi
}}
complete -F _{PROG} {PROG}
"""


def zsh_script(parser: argparse.ArgumentParser, subparsers: dict) -> str:
    """A zsh completion script for ``tdcontrol`` (through zsh's bash compatibility)."""
    return (f"# zsh completion for {PROG}; enable with: eval \"$({PROG} completion zsh)\"\n"
            "autoload -U +X bashcompinit && bashcompinit\n"
            + bash_script(parser, subparsers))


def _run(args) -> int:
    parser, subparsers = args._parsers
    print((bash_script if args.shell == "bash" else zsh_script)(parser, subparsers), end="")
    return EXIT_OK


COMMAND = Command(
    "completion", "print a shell completion script (bash or zsh)",
    "Print a completion script for bash or zsh, generated from the command line itself. "
    f"Enable it with eval \"$({PROG} completion bash)\" in ~/.bashrc (or zsh in ~/.zshrc).",
    _configure, _run, computes=False)
