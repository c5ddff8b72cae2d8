"""scripts/uv_args.py: pip's configuration, as ``pip config list`` prints it, given to uv."""
import importlib.util
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "uv_args.py"
_spec = importlib.util.spec_from_file_location("uv_args", SCRIPT)
uv_args = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(uv_args)

LISTING = """global.cert='/etc/ssl/certs/ca-certificates.crt'
global.constraint='/etc/xdg/pip/constraints.txt'
global.extra-index-url='file:///opt/pypi/simple file:///opt/pypi-more/simple'
global.find-links='/global/wheels'
install.find-links='/install/wheels'
:env:.default-timeout='180'
:env:.disable-pip-version-check='1'
:env:.find-links='/env/wheels'
download.find-links='/download/wheels'
"""


def test_the_environment_overrides_the_install_section_which_overrides_global():
    settings = uv_args.pip_settings(LISTING)
    assert settings["find-links"] == "/env/wheels"
    assert uv_args.pip_settings(LISTING.replace(":env:.find-links='/env/wheels'\n", ""))["find-links"] \
        == "/install/wheels"
    assert settings["extra-index-url"] == "file:///opt/pypi/simple file:///opt/pypi-more/simple"


def test_every_index_link_and_constraint_is_an_option_and_the_certificate_is_the_environment():
    args, env = uv_args.uv_arguments(uv_args.pip_settings(LISTING))
    assert args[:2] == ["--index-strategy", "unsafe-best-match"]  # pip's choice over all indexes
    pairs = list(zip(args[2::2], args[3::2], strict=True))
    assert sorted(pairs) == sorted([("--constraint", "/etc/xdg/pip/constraints.txt"),
                                    ("--extra-index-url", "file:///opt/pypi/simple"),
                                    ("--extra-index-url", "file:///opt/pypi-more/simple"),
                                    ("--find-links", "/env/wheels")])
    assert sorted(env) == ["SSL_CERT_FILE=/etc/ssl/certs/ca-certificates.crt", "UV_HTTP_TIMEOUT=180"]


def test_a_setting_without_a_translation_leaves_the_install_to_pip():
    assert uv_args.uv_arguments({"proxy": "http://proxy:3128"}) is None
    assert uv_args.uv_arguments({"no-index": "false"}) == (["--index-strategy", "unsafe-best-match"], [])
    assert "--no-index" in uv_args.uv_arguments({"no-index": "1"})[0]
