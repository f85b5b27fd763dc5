"""One report, one voice (issue 26): a problem that the built-in path and the self-check both notice is worded
once in the report's ``warnings``, and the report carries one silhouette IoU.

The photo is the rendered A-pose cut at the thighs: the person stage (part of the built-in path) notices the
legs below the knees are outside the photo and says so, and the self-check, given the same estimated parts,
grades and words them again. Which problem a sentence is about is read from its words here (the oracle is
the photo's own content: only the legs are missing), not from the code's bookkeeping."""

import numpy as np
import pytest
from PIL import Image

from character_from_photo import pipeline

# what a sentence is about, by the words a reader would look for
PROBLEMS = {
    "parts outside the photo": ("outside the photo", "were estimated"),
    "outline": ("outline", "silhouette", "iou"),
    "loose fit": ("loosely", "miss the photo's landmarks"),
    "landmarks hidden": ("clearly visible",),
}


@pytest.fixture(scope="module")
def cut_report(rendered_photos, tmp_path_factory):
    item = next(i for i in rendered_photos if i["name"] == "a_pose_average")
    rgb = np.asarray(Image.open(item["photo"]).convert("RGB"))
    cut = int(round(0.5 * (item["coco17"][11:13, 1].mean() + item["coco17"][13:15, 1].mean())))
    path = tmp_path_factory.mktemp("cut") / "thighs.png"
    Image.fromarray(rgb[:cut]).save(path)
    options = pipeline.Options(texture_size=1024, target_faces=20000, path="builtin")
    return pipeline.run(str(path), options).report


def test_each_problem_is_worded_once(cut_report):
    warnings = cut_report["warnings"]
    assert len(warnings) == len(set(warnings)), warnings
    about = {p: [w for w in warnings if any(k in w.lower() for k in keys)] for p, keys in PROBLEMS.items()}
    # both noticed the missing legs: the person stage's warnings and the self-check's both hold the sentence
    assert cut_report["quality"]["numbers"]["estimated_parts"] == ["the legs from the knees down"]
    assert any("outside the photo" in w for w in cut_report["quality"]["warnings"])
    assert len(about["parts outside the photo"]) == 1, about["parts outside the photo"]
    for problem, said in about.items():
        assert len(said) <= 1, f"{problem} is worded {len(said)} times: {said}"


def test_one_silhouette_iou(cut_report):
    def iou_keys(d, at=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from iou_keys(v, f"{at}{k}.")
            elif "iou" in k.lower() and k != "body_iou":  # body_iou: the fitted body alone, not the outline
                yield f"{at}{k}"

    outside_quality = [k for k in iou_keys({k: v for k, v in cut_report.items() if k != "quality"})]
    assert outside_quality == ["silhouette_iou"], outside_quality
    assert cut_report["silhouette_iou"] == cut_report["quality"]["checks"]["silhouette_iou"]["value"]
