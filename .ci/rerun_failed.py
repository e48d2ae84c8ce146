"""Run once more, one process, exactly the tests a JUnit XML report lists as failed or errored.

Used by ``.ci/run`` for the slow suite: XLA's CPU compiler aborted a worker now and then
(SIGABRT inside ``backend_compile_and_load``, a different test each time), which xdist reports
as a failure. A test that fails again here fails CI. Exit code: pytest's, or 0 when the report
lists no failed test, 3 when it cannot be read.
"""

import subprocess
import sys
import xml.etree.ElementTree as ET


def failed_ids(path: str) -> list[str]:
    ids = []
    for case in ET.parse(path).iter("testcase"):
        if any(ch.tag in ("failure", "error") for ch in case):
            cls, name = case.get("classname", ""), case.get("name", "")
            if not cls.startswith("tests.") or not name:
                continue
            ids.append(cls.replace(".", "/") + ".py::" + name)
    return sorted(set(ids))


def main() -> int:
    try:
        ids = failed_ids(sys.argv[1])
    except (OSError, ET.ParseError) as e:
        print(f"rerun: cannot read {sys.argv[1]}: {e}", file=sys.stderr)
        return 3
    if not ids:
        print("rerun: the report lists no failed test", file=sys.stderr)
        return 0
    print("rerun once:", *ids, sep="\n  ", file=sys.stderr)
    extra = sys.argv[2:]
    return subprocess.call([sys.executable, "-m", "pytest", "-q", "-m", "slow", "-n", "0", *extra, *ids])


if __name__ == "__main__":
    sys.exit(main())
