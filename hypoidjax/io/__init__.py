"""Configs (`hypoidjax.io.config`) and the atomic result writers shared by the CLI and the studies."""

from .tables import branch_table as branch_table
from .writers import (
    OutputError as OutputError,
    atomic_write as atomic_write,
    check_output_dir as check_output_dir,
    prepare_output_dir as prepare_output_dir,
    read_csv as read_csv,
    to_jsonable as to_jsonable,
    write_csv as write_csv,
    write_json as write_json,
    write_text as write_text,
)
