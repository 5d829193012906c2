"""The ``icr-jax`` command line: ``_main`` (the parser, compute and render), ``_report`` (what
compute prints and saves), ``_sweep`` (the sweep command)."""
from icr_jax.cli._main import (COMMAND_MODULES, CLIError, Command, add_contact_arguments, add_model_arguments,
                               add_output_arguments, add_test_arguments, add_tws_arguments, build_parser,
                               contact_from_args, default_commands, enable_x64_if, load_model, main,
                               split_host_cpu, tws_from_args, write_json)

__all__ = ["main", "build_parser", "default_commands", "Command", "COMMAND_MODULES", "CLIError",
           "add_model_arguments", "add_contact_arguments", "add_tws_arguments", "add_test_arguments",
           "add_output_arguments", "load_model", "contact_from_args", "tws_from_args", "write_json",
           "enable_x64_if", "split_host_cpu"]
