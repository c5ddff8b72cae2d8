"""Print the ``uv pip install`` options that give the install pip's own configuration.

    python scripts/uv_args.py      # "arg VALUE" and "env NAME=VALUE" lines; exit 1 if pip's
                                   # configuration has a setting this does not translate (setup.sh
                                   # then uses pip)

uv reads no pip configuration (``pip.conf``, ``PIP_*``), so ``scripts/setup.sh`` passes it the
indexes, links, constraints and certificate that ``pip config list`` shows, and
``--index-strategy unsafe-best-match``: the best version over all indexes, as pip picks (uv's
default takes every version of a package from the first index that has it).
"""
from __future__ import annotations

import ast
import subprocess
import sys

# pip setting -> uv option (values split on whitespace, one option per value)
OPTIONS = {"index-url": "--index-url", "extra-index-url": "--extra-index-url",
           "find-links": "--find-links", "constraint": "--constraint",
           "trusted-host": "--allow-insecure-host"}
FLAGS = {"no-index": "--no-index"}
ENVIRONMENT = {"cert": "SSL_CERT_FILE", "default-timeout": "UV_HTTP_TIMEOUT", "timeout": "UV_HTTP_TIMEOUT"}
HARMLESS = {"disable-pip-version-check", "no-cache-dir", "quiet", "verbose", "progress-bar",
            "root-user-action", "no-input", "no-color"}
PRIORITY = {":env:": 2, "install": 1, "global": 0}  # the environment over the command's section over global


def pip_settings(listing: str) -> dict[str, str]:
    """``pip config list``'s ``section.key='value'`` lines -> {key: value} of the sections that
    apply to ``pip install``, the highest priority kept."""
    chosen: dict[str, tuple[int, str]] = {}
    for line in listing.splitlines():
        name, _, value = line.partition("=")
        section, _, key = name.rpartition(".")
        if section not in PRIORITY:
            continue
        rank = PRIORITY[section]
        if key not in chosen or rank > chosen[key][0]:
            chosen[key] = (rank, ast.literal_eval(value))
    return {key: value for key, (_, value) in chosen.items()}


def uv_arguments(settings: dict[str, str]) -> tuple[list[str], list[str]] | None:
    """(uv's arguments, its environment as ``NAME=value``) for pip's ``settings``, or None when
    one of them has no translation here."""
    args, env = ["--index-strategy", "unsafe-best-match"], []
    for key, value in settings.items():
        if key in OPTIONS:
            for item in value.split():
                args += [OPTIONS[key], item]
        elif key in FLAGS:
            if value.strip().lower() in ("1", "true", "yes", "on"):
                args.append(FLAGS[key])
        elif key in ENVIRONMENT:
            env.append(f"{ENVIRONMENT[key]}={value}")
        elif key not in HARMLESS:
            return None
    return args, env


def main() -> int:
    try:
        listing = subprocess.run([sys.executable, "-m", "pip", "config", "list"], capture_output=True,
                                 text=True, check=True).stdout
        translated = uv_arguments(pip_settings(listing))
    except (subprocess.CalledProcessError, ValueError, SyntaxError):  # no listing, or one not read here
        return 1  # setup.sh installs with pip
    if translated is None:
        return 1
    args, env = translated
    print("\n".join([f"env {e}" for e in env] + [f"arg {a}" for a in args]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
