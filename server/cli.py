"""The `avstudio` command: one root that gathers each package's sub-commands."""

import typer

from demos_store.cli import faults_app
from server.demos_cli import demos_app  # + the studio's policy versions (effort)
from server.bus_cli import bus_app
from server.serve import serve_command
from trainer.cli import experiment_command, train_command
from trainer.policy_convert import policies_app
from trainer.service_cli import trainer_service_command
from twin.cli import app as twin_app
from twin.perception.cli import perceive_app

app = typer.Typer(
    help="AV Studio: bin-picking twin, demonstrations, training and the operator studio.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
app.add_typer(twin_app, name="twin")
app.add_typer(demos_app, name="demos")
app.add_typer(faults_app, name="faults")
app.command("train")(train_command)
app.command("experiment")(experiment_command)
app.add_typer(perceive_app, name="perceive")
app.command("serve")(serve_command)
app.command("trainer-service")(trainer_service_command)
app.add_typer(bus_app, name="bus")
app.add_typer(policies_app, name="policies")

if __name__ == "__main__":
    app()
