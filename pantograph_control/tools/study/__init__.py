"""The paper's simulation study (section 7, Table 3) and the demo; docs/reproducing.md says what runs and how."""

from pantograph_control.tools.study.cli import main
from pantograph_control.tools.study.demo import DEMO_CASE, run_demo, write_series_bag
from pantograph_control.tools.study.nodes import node_parameters, run_through_nodes
from pantograph_control.tools.study.outputs import write_outputs
from pantograph_control.tools.study.plan import (
    DEFAULT_SEEDS, NOISE_FREE_GAINS, OBSERVER_TYPE, PAYLOAD_CHANGE, TABLE3_TRAJECTORIES, TRANSIENT_S, Case,
    gains_file, load_paper_table, paper_value, plan_cases
)
from pantograph_control.tools.study.runners import RunOutput, load_study_settings, run_cases, simulate_case
from pantograph_control.tools.study.schema import SchemaError, validate_record, validate_results
