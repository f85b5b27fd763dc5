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


def template_text(m, blender, python=None, name="Character from Photo"):
    out, n = m["output"], len(m["chunks"])
    params = [
        ("Input", "PATH", m["input"], "The folder of photos the plan was made from (as the workers see it).",
         {"objectType": "DIRECTORY", "dataFlow": "IN"}),
        ("Output", "PATH", out, "The plan's output folder: results, .farm/manifest.json, logs.",
         {"objectType": "DIRECTORY", "dataFlow": "INOUT"}),
        ("Blender", "STRING", blender, "The workers' Blender executable (run as blender -b --factory-startup "
         "--python-exit-code 1 --python batch.py --), or a command that takes the batch's arguments, such as "
         "the development launcher tools/charphoto.", {}),
        ("FarmTool", "PATH", FARM_ENTRY, "The farm/ folder of Character from Photo (beside batch.py).",
         {"objectType": "DIRECTORY", "dataFlow": "IN"}),
        ("Python", "STRING", python or sys.executable, "Any Python 3.9+ on the workers, to run the farm tool.", {}),
    ]
    lines = ["specificationVersion: 'jobtemplate-2023-09'", f"name: {_q(name)}",
             f"description: {_q(str(m['photos']) + f' photo(s) in {n} chunk(s); written by farm openjd')}",
             "parameterDefinitions:"]
    for pname, ptype, default, desc, extra in params:
        lines += [f"- name: {pname}", f"  type: {ptype}", f"  default: {_q(default)}", f"  description: {_q(desc)}"]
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
    path = os.path.join(mf.farm_dir(m["output"]), "openjd-job.yaml")
    mf.write_atomic(path, template_text(m, blender, python))
    return path
