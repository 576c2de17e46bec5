"""Where the client finds the service and its token.

In order: the arguments given (`Client(url, token)`, `frazil --url --token`), the
environment (`FRAZIL_URL`, `FRAZIL_TOKEN`), a config file, the default URL
`http://127.0.0.1:8000` with no token (a service for yourself needs none). The config
file is `$FRAZIL_CONFIG`, else `$XDG_CONFIG_HOME/frazil/client.toml` (default
`~/.config/frazil/client.toml`), TOML with two keys:

    url = "https://frazil.lab.example.org"
    token = "..."      # from `frazil-service users add NAME`; keep the file 0600
"""
from __future__ import annotations

import os
import pathlib
import stat
import tomllib
from dataclasses import dataclass
from typing import Optional

DEFAULT_URL = "http://127.0.0.1:8000"
KEYS = ("url", "token")


class ConfigError(ValueError):
    """A config file that cannot be used; the message says which file and what to do."""


@dataclass(frozen=True)
class Settings:
    url: str
    token: Optional[str]
    source: str  # where the URL came from: argument, FRAZIL_URL, the file's path, default


def config_path() -> pathlib.Path:
    if os.environ.get("FRAZIL_CONFIG"):
        return pathlib.Path(os.environ["FRAZIL_CONFIG"]).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or str(pathlib.Path.home() / ".config")
    return pathlib.Path(base) / "frazil" / "client.toml"


def read_config(path: pathlib.Path) -> dict:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        if os.environ.get("FRAZIL_CONFIG"):
            raise ConfigError(f"FRAZIL_CONFIG names {path}, which does not exist: create it "
                              f"(url = \"...\", token = \"...\") or unset FRAZIL_CONFIG") from None
        return {}
    except OSError as e:
        raise ConfigError(f"cannot read the config file {path}: {e.strerror}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        raise ConfigError(f"config file {path} is not valid TOML ({e}); it holds two keys: "
                          f"url = \"http://host:8000\" and token = \"...\"") from None
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise ConfigError(f"config file {path}: unknown key {unknown[0]!r} (the keys are url and token)")
    for k in KEYS:
        if k in data and not isinstance(data[k], str):
            raise ConfigError(f"config file {path}: {k} must be a string, e.g. {k} = \"...\"")
    if "token" in data:
        try:
            if path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
                raise ConfigError(f"config file {path} holds a token and others may read it: chmod 600 {path}")
        except OSError:
            pass
    return data


def load_settings(url: Optional[str] = None, token: Optional[str] = None) -> Settings:
    path = config_path()
    file = read_config(path)
    if url:
        src = "argument"
    elif os.environ.get("FRAZIL_URL"):
        url, src = os.environ["FRAZIL_URL"], "FRAZIL_URL"
    elif file.get("url"):
        url, src = file["url"], str(path)
    else:
        url, src = DEFAULT_URL, "default"
    if not token:
        token = os.environ.get("FRAZIL_TOKEN") or file.get("token") or None
    url = url.rstrip("/")
    if not url.startswith(("http://", "https://")):
        raise ConfigError(f"the service URL {url!r} (from {src}) must start with http:// or https://")
    return Settings(url=url, token=token, source=src)
