"""Which parameters a recipe entry reads and writes is declared by each command, never read from help text."""
import click
import pytest

from bakekit_cli.main import COMMANDS, cli
from bakekit_cli.options import recipe_roles
from bakekit_cli.run import NOT_IN_RECIPES, _role, command_spec

RECIPE_COMMANDS = [c for c in COMMANDS if c not in NOT_IN_RECIPES]


def _roles(name):
    return {k: p.role for k, p in command_spec(name).params.items()}


@pytest.mark.parametrize("name", RECIPE_COMMANDS)
def test_every_path_and_positional_parameter_has_a_declared_role(name):
    cmd = cli.get_command(None, name)
    declared = cmd.recipe_roles
    for p in cmd.params:
        if isinstance(p, click.Argument) or isinstance(p.type, (click.Path, click.File)):
            assert declared.get(p.name) in ("input", "output", "value"), (name, p.name)
    assert declared["depfile"] == "output"


def test_the_declared_roles():
    files = {c: {k: r for k, r in _roles(c).items() if r != "value"} for c in RECIPE_COMMANDS}
    assert files["mesh"] == {"high": "input", "low": "input", "output": "output", "cage": "input",
                             "miss_mask": "output", "coverage_out": "output", "low_out": "output",
                             "depfile": "output"}
    assert files["compare"] == {"a": "input", "b": "input", "mask": "input", "coverage": "input",
                                "heatmap": "output", "depfile": "output"}
    assert files["lightvec"] == {"source": "input", "output": "output", "texture": "output", "depfile": "output"}
    assert files["bump"] == {"output": "output", "bump_map": "input", "mesh": "output", "height_out": "output",
                             "depfile": "output"}


@pytest.mark.parametrize("name", RECIPE_COMMANDS)
def test_editing_help_text_cannot_change_roles(name, monkeypatch):
    before = _roles(name)
    cmd = cli.get_command(None, name)
    for wording in ("Write this file.", "Also write a mask.", "The file to read.", ""):
        for p in cmd.params:
            if isinstance(p, click.Option):
                monkeypatch.setattr(p, "help", wording)
        assert _roles(name) == before, wording


def test_a_path_parameter_without_a_declared_role_is_a_programming_error():
    @recipe_roles(source="input")
    @click.command()
    @click.argument("source", type=click.Path())
    @click.option("--mask-out", type=click.Path(), help="Also write the mask.")
    @click.option("--count", type=int, default=1)
    def command(source, mask_out, count):
        pass

    params = {p.name: p for p in command.params}
    assert _role(command, params["source"]) == "input"
    assert _role(command, params["count"]) == "value"  # names no file: needs no declaration
    with pytest.raises(TypeError, match="mask_out"):
        _role(command, params["mask_out"])
    with pytest.raises(ValueError, match="nothing"):
        recipe_roles(nothing="input")(command)
    with pytest.raises(ValueError, match="valid: input, output, value"):
        recipe_roles(source="read")


def test_a_command_with_no_declaration_is_a_programming_error():
    @click.command()
    @click.argument("source", type=click.Path())
    def command(source):
        pass

    with pytest.raises(TypeError, match="declares no recipe roles"):
        _role(command, command.params[0])
