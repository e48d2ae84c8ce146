"""Run once more, in one process, every slow test that the JUnit XML report does not record as
passed or skipped: the failed ones and any that never ran.

Used by ``.ci/run`` when the slow suite exits non-zero. XLA's CPU compiler aborted a worker now
and then (SIGABRT inside ``backend_compile_and_load``; "Cannot allocate memory" with memory
free: a long-lived worker's compiled programs used up the kernel's memory-map limit, which
``tests/conftest.py`` now guards against), which xdist reports as a failure; once it ended the
whole run early with an INTERNALERROR, leaving tests that never ran. A test that fails here
fails CI. Exit code: pytest's, 0 when every slow test already passed, 3 when the report or the
collection cannot be read.
"""

import subprocess
import sys
import xml.etree.ElementTree as ET


def _test_id(case) -> str | None:
    cls, name = case.get("classname", ""), case.get("name", "")
    if not cls.startswith("tests.") or not name:
        return None
    return cls.replace(".", "/") + ".py::" + name


def done_ids(path: str) -> set[str]:
    """Ids of the test cases the report records as passed or skipped."""
    done = set()
    for case in ET.parse(path).iter("testcase"):
        tid = _test_id(case)
        if tid is not None and not any(ch.tag in ("failure", "error") for ch in case):
            done.add(tid)
    return done


def slow_ids() -> list[str]:
    """Ids of every test the slow selection collects."""
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "--collect-only", "-m", "slow", "-n", "0", "-p", "no:timeout"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return [line.strip() for line in out.splitlines() if "::" in line and line.startswith("tests/")]


def main() -> int:
    try:
        done = done_ids(sys.argv[1])
        todo = [t for t in slow_ids() if t not in done]
    except (OSError, ET.ParseError, subprocess.CalledProcessError) as e:
        print(f"rerun: cannot read the report or collect the slow tests: {e}", file=sys.stderr)
        return 3
    if not todo:
        print("rerun: every slow test passed", file=sys.stderr)
        return 0
    print(f"rerun once, {len(todo)} tests (failed or never run):", *todo, sep="\n  ", file=sys.stderr)
    return subprocess.call([sys.executable, "-m", "pytest", "-q", "-m", "slow", "-n", "0", *sys.argv[2:], *todo])


if __name__ == "__main__":
    sys.exit(main())
