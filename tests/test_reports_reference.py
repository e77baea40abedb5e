"""The report's main-table caption names the 3D reference the results were evaluated against."""

import pandas as pd

from mvbench.triangulation import describe_method
from reports.report import write_report
from reports.synthetic import synthetic_per_infant


def test_caption_names_the_reference_and_its_settings(tmp_path):
    df = synthetic_per_infant()
    ref = describe_method()
    for name, refs in (("with", [ref, ref]), ("without", None)):
        d = tmp_path / name
        d.mkdir()
        df.to_csv(d / "per_infant.csv", index=False)
        if refs:
            pd.DataFrame({"model": ["base", "ours"], "subject": "s1", "session": "a", "recording": "r",
                          "metric": "mpjpe", "value": [1.0, 2.0], "n": 1, "reference": refs}
                         ).to_csv(d / "per_recording.csv", index=False)
        write_report([d], "base", tmp_path / f"rep_{name}")
    main_with = (tmp_path / "rep_with" / "main.md").read_text()
    assert f"3D reference: {ref}." in main_with and main_with.count("3D reference") == 1
    assert "σ 150 mm, gate 0.5, homogeneous DLT" in main_with
    assert "3D reference" in (tmp_path / "rep_with" / "main_standalone.tex").read_text()
    assert "3D reference" not in (tmp_path / "rep_without" / "main.md").read_text()
