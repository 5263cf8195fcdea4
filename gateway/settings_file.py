"""Layered settings: a table of a TOML file, then `PCC_*` environment variables, then options.

The mesh (`pcc.gateway.acquisition.settings`, table `[mesh]` or the top level) and the service
(`pcc.gateway.service.settings`, table `[serve]`) read the same file in the same order of precedence;
this module is that mechanism, once. pydantic-settings asks a settings class for its sources at
construction time, so the file's data reaches the source through a context variable set around
that one construction.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any, TypeVar

from pydantic import ValidationError
from pydantic_settings import BaseSettings, PydanticBaseSettingsSource

from pcc.errors import UserError

#: The tables a configuration file may have besides the mesh's own keys: one per area of settings.
#: A table not named here (a typo such as `[sevre]`) is refused instead of silently ignored.
SECTIONS: tuple[str, ...] = ("mesh", "serve", "mqtt")

T = TypeVar("T", bound=BaseSettings)

_FILE_DATA: ContextVar[dict[str, Any] | None] = ContextVar("_PCC_SETTINGS_FILE_DATA", default=None)


class _FileTableSource(PydanticBaseSettingsSource):
    """The lowest layer: the table read from the configuration file."""

    def get_field_value(self, field, field_name):  # pragma: no cover - __call__ does the work
        return None, field_name, False

    def __call__(self) -> dict[str, Any]:
        return dict(_FILE_DATA.get() or {})


def layered_sources(settings_cls, init_settings, env_settings) -> tuple[PydanticBaseSettingsSource, ...]:
    """For `settings_customise_sources`: options win over the environment, which wins over the file."""
    return (init_settings, env_settings, _FileTableSource(settings_cls))


@contextmanager
def file_layer(file_data: dict[str, Any]) -> Iterator[None]:
    """Make `file_data` the file layer of the settings constructed inside the block."""
    token = _FILE_DATA.set(file_data)
    try:
        yield
    finally:
        _FILE_DATA.reset(token)


def read_toml_file(path: str | Path) -> dict[str, Any]:
    """The whole file; a missing or malformed one is a UserError naming it."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"configuration file {path} does not exist")
    try:
        return tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"configuration file {path} is not valid TOML: {exc}") from exc


def check_sections(data: dict[str, Any], path: str | Path, own_keys: set[str]) -> None:
    """Refuse a top-level table that is neither one of SECTIONS nor one of `own_keys`."""
    for key, value in data.items():
        if isinstance(value, dict) and key not in SECTIONS and key not in own_keys:
            raise UserError(f"configuration file {path}: unknown table [{key}] (known: "
                            f"{', '.join(f'[{s}]' for s in SECTIONS)}, or the mesh's own keys at the top level)")


def table(data: dict[str, Any], name: str, path: str | Path) -> dict[str, Any]:
    """The table `name` of a parsed file (empty when absent); a non-table is a UserError."""
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise UserError(f"configuration file {path}: `{name}` must be a table")
    return value


def load_table_settings(settings_cls: type[T], path: str | Path | None, section: str, overrides: dict[str, Any]) -> T:
    """`settings_cls` from the `[section]` table of the file, then `PCC_*` environment, then
    `overrides` (None values ignored); a bad value is a UserError naming it."""
    file_data = table(read_toml_file(path), section, path) if path is not None else {}
    init = {k: v for k, v in overrides.items() if v is not None}

    class _Layered(settings_cls):  # type: ignore[valid-type, misc]
        @classmethod
        def settings_customise_sources(cls, settings_cls_, init_settings, env_settings, dotenv_settings,
                                       file_secret_settings):
            return layered_sources(settings_cls_, init_settings, env_settings)

    try:
        with file_layer(file_data):
            layered = _Layered(**init)
    except ValidationError as exc:
        parts = [f"{'.'.join(str(p) for p in e['loc']) or section}: {e['msg']}" for e in exc.errors()]
        raise UserError(f"invalid {section} settings: " + "; ".join(parts)) from None
    return settings_cls.model_construct(**dict(layered))
