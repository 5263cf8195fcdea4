"""The `pcc` console script.

Each stage of the data flow owns its sub-command in its own package (`pcc.simulator.cli`,
`pcc.firmware_protocol.emulator.cli`, `pcc.gateway.cli`, `pcc.models.cli`); this module only finds them, lazily, so that
`pcc serve` never imports torch and `pcc --help` is fast.
"""

from __future__ import annotations

import importlib
import sys

import click

from pcc.errors import UserError

# command name -> "module:attribute" of a click.Command
COMMANDS: dict[str, str] = {
    "simulate": "pcc.simulator.cli:simulate",
    "emulate": "pcc.firmware_protocol.emulator.cli:emulate",
    "serve": "pcc.gateway.cli:serve",
    "record": "pcc.gateway.acquisition.record_cli:record",
    "replay": "pcc.gateway.replay_cli:replay",
    "demo": "pcc.gateway.cli:demo",
    "pdr": "pcc.models.pdr_cli:pdr",
    "train": "pcc.models.cli:train",
    "evaluate": "pcc.models.cli:evaluate",
    "quantize": "pcc.models.cli:quantize",
    "experiment": "pcc.models.experiments.cli:experiment",
}


class LazyGroup(click.Group):
    """A group whose commands are imported only when invoked (or listed by --help)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
            return getattr(module, attr)
        except (ImportError, AttributeError) as exc:
            missing = str(exc)

            @click.command(name=cmd_name, help=f"(not available: {missing})")
            def unavailable() -> None:
                raise UserError(f"`pcc {cmd_name}` is not available in this installation: {missing}")

            return unavailable


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
def cli() -> None:
    """Passive channel charting on a DW1000 UWB mesh: simulate, emulate, train, serve."""


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; user mistakes become one line on stderr and exit status 2."""
    try:
        cli.main(args=argv, prog_name="pcc", standalone_mode=False)
    except UserError as exc:
        click.echo(f"error: {exc}", err=True)
        return 2
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        return exc.exit_code or 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
