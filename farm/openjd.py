"""Open Job Description: a job template (``jobtemplate-2023-09``) for the plan's chunks.

One step; its task parameter ``Chunk`` ranges over every chunk (a chunk whose photos are all complete ends at
once without starting Blender, so the same template resumes a batch). The paths and the Blender executable
are job parameters, so a farm (AWS Deadline Cloud, or ``openjd run`` locally) maps them for its workers.
Written as YAML by hand: JSON strings are valid YAML scalars, and no YAML library is needed.
"""

import json
import os
import sys

from . import manifest as mf
from .slurm import FARM_ENTRY


def _q(value):
    return json.dumps(value, ensure_ascii=False)


def parameters(m, blender, python=None):
    """The job parameter values for this plan on this machine (a shared file system: the workers too)."""
    return {"Input": m["input"], "Output": m["output"], "Blender": blender, "FarmTool": FARM_ENTRY,
            "Python": python or sys.executable}


def template_text(m, blender, python=None, name="Character from Photo"):
    """The template. OpenJD allows PATH defaults only inside the template's folder, so the paths have none:
    they come with the job (``openjd run --job-param file://openjd-params.json``, or a farm's submitter)."""
    n = len(m["chunks"])
    values = parameters(m, blender, python)
    params = [
        ("Input", "PATH", None, "The folder of photos the plan was made from (as the workers see it).",
         {"objectType": "DIRECTORY", "dataFlow": "IN"}),
        ("Output", "PATH", None, "The plan's output folder: results, .farm/manifest.json, logs.",
         {"objectType": "DIRECTORY", "dataFlow": "INOUT"}),
        ("Blender", "STRING", values["Blender"], "The workers' Blender executable (run as blender -b "
         "--factory-startup --python-exit-code 1 --python batch.py --), or a command that takes the batch's "
         "arguments, such as the development launcher tools/charphoto.", {}),
        ("FarmTool", "PATH", None, "The farm/ folder of Character from Photo (beside batch.py).",
         {"objectType": "DIRECTORY", "dataFlow": "IN"}),
        ("Python", "STRING", values["Python"], "Any Python 3.9+ on the workers, to run the farm tool.", {}),
    ]
    lines = ["specificationVersion: 'jobtemplate-2023-09'", f"name: {_q(name)}",
             f"description: {_q(str(m['photos']) + f' photo(s) in {n} chunk(s); written by farm openjd')}",
             "parameterDefinitions:"]
    for pname, ptype, default, desc, extra in params:
        lines += [f"- name: {pname}", f"  type: {ptype}", f"  description: {_q(desc)}"]
        lines += [f"  default: {_q(default)}"] if default is not None else []
        lines += [f"  {k}: {v}" for k, v in extra.items()]
    args = ["{{Param.FarmTool}}", "task", "--output", "{{Param.Output}}", "--input", "{{Param.Input}}",
            "--chunk", "{{Task.Param.Chunk}}", "--blender", "{{Param.Blender}}"]
    lines += ["steps:", "- name: Characters", "  parameterSpace:", "    taskParameterDefinitions:",
              "    - name: Chunk", "      type: INT", f"      range: {_q(f'0-{n - 1}')}",
              "  script:", "    actions:", "      onRun:", "        command: '{{Param.Python}}'",
              "        args:"]
    lines += [f"        - {_q(a)}" for a in args]
    return "\n".join(lines) + "\n"


def write_template(m, blender, python=None):
    """Write ``.farm/openjd-job.yaml`` and ``.farm/openjd-params.json``; returns their paths."""
    fd = mf.farm_dir(m["output"])
    path, params = os.path.join(fd, "openjd-job.yaml"), os.path.join(fd, "openjd-params.json")
    mf.write_atomic(path, template_text(m, blender, python))
    mf.write_atomic(params, json.dumps(parameters(m, blender, python), indent=1, ensure_ascii=False) + "\n")
    return path, params
