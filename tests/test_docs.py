"""The API reference builds with Sphinx, numpydoc's validation as errors (issue: 'API reference')."""

import shutil
import subprocess
import sys

from conftest import ROOT, public_modules

DOCS = ROOT / "docs"


def test_the_reference_lists_every_public_module():
    listed = [line.strip() for line in (DOCS / "api.rst").read_text().splitlines()
              if line.strip().startswith("schedopt.")]
    assert sorted(listed) == public_modules()


def test_the_reference_builds_without_a_warning(tmp_path):
    src = tmp_path / "docs"
    shutil.copytree(DOCS, src, ignore=shutil.ignore_patterns("_build", "generated"))
    out = tmp_path / "html"
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-j", "auto", "-W", "--keep-going", "-q", "-b", "html",
                           str(src), str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-6000:]
    page = (out / "generated" / "schedopt.schedule.html").read_text()
    assert 'id="schedopt.schedule.Schedule"' in page
    # Units are part of the reference: the schedule's dwell is documented in seconds.
    assert "[s]" in page
