"""The paper's simulation study (section 7, Table 3) and the demo; docs/reproducing.md says how to run them.

Every registered controller runs the Table 3 trajectories and ``pick_and_place`` at 0 and 4 kg,
plus the noise case at 0 and 4 kg (``sine_20`` with noisy positions, velocity from the plant or
the disturbance observer); every model-based controller runs it all again with the online
payload estimate (``-pe`` runs), FFOPID runs a run-time payload change (0 -> 4 kg, in-process), and
every controller runs the commanded motions of :mod:`.commanded` (in-process);
each run is in-process on the PyBullet plant or through the three nodes in lockstep, measured
with the report's definitions. The noise-free rows run with the noise-free gains overlay
(``config/noise_free.yaml``), the noise rows with the parameter file's (noisy) design.

Modules: :mod:`.commanded` (the commanded motions), :mod:`.plan` (the cases, the paper's numbers), :mod:`.schema` (the ``results.json``
record), :mod:`.runners` (the settings, loaded once, and the in-process runs), :mod:`.nodes` (through the
nodes), :mod:`.outputs` (JSON, Markdown,
plots), :mod:`.demo` (one case, recorded and reported), :mod:`.cli` (``pantograph_experiment``).
"""

from pantograph_control.tools.study.cli import main
from pantograph_control.tools.study.demo import DEMO_CASE, run_demo, write_series_bag
from pantograph_control.tools.study.commanded import COMMANDS, commanded_motion
from pantograph_control.tools.study.outputs import (
    commanded_markdown, gains_markdown, noise_markdown, noise_statistics, plot_payload_estimates, plot_table3,
    runs_markdown, table3_markdown, write_outputs
)
from pantograph_control.tools.study.plan import (
    COMMANDED_TRAJECTORY, DEFAULT_SEEDS, NOISE_FREE_GAINS, NOISE_VARIANCE_M2, OBSERVER_TYPE, PAPER_CONTROLLER,
    PAYLOAD_CHANGE, PAYLOADS_KG, START_DESCRIPTION, TABLE3_TRAJECTORIES, TRANSIENT_S, VELOCITY_SOURCES, Case,
    gains_file, load_paper_table, model_based_controllers, paper_value, plan_cases
)
from pantograph_control.tools.study.nodes import node_parameters, nodes_runner, run_through_nodes
from pantograph_control.tools.study.runners import (
    RunOutput, StudySettings, error_record, load_study_settings, record_from_series, run_cases, simulate_case
)
from pantograph_control.tools.study.schema import (
    BACKENDS, SCHEMA_VERSION, RunRecord, SchemaError, validate_record, validate_results
)

__all__ = [
    "BACKENDS", "COMMANDED_TRAJECTORY", "COMMANDS", "DEFAULT_SEEDS", "DEMO_CASE", "NOISE_FREE_GAINS",
    "NOISE_VARIANCE_M2", "OBSERVER_TYPE", "PAPER_CONTROLLER", "PAYLOAD_CHANGE", "PAYLOADS_KG", "SCHEMA_VERSION",
    "START_DESCRIPTION", "TABLE3_TRAJECTORIES", "TRANSIENT_S", "VELOCITY_SOURCES", "Case", "RunOutput", "RunRecord",
    "SchemaError", "StudySettings", "commanded_markdown", "commanded_motion", "error_record", "gains_file",
    "gains_markdown", "load_paper_table", "load_study_settings", "main", "model_based_controllers",
    "node_parameters", "nodes_runner", "noise_markdown", "noise_statistics", "paper_value", "plan_cases",
    "plot_payload_estimates", "plot_table3", "record_from_series", "run_cases", "run_demo", "run_through_nodes",
    "runs_markdown", "simulate_case", "table3_markdown", "validate_record", "validate_results", "write_outputs",
    "write_series_bag"
]
