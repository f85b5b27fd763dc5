// SPDX-License-Identifier: GPL-3.0-or-later
//
// A Flamenco custom job type for Character from Photo farm batches.
//
// UNTESTED: Flamenco cannot be installed from the registries this project's machines reach, so this file has
// never run on a Flamenco Manager. It follows Flamenco 3's documented job-type API (JOB_TYPE, compileJob,
// author.Task, author.Command "exec"). The tested engines are Slurm and Open Job Description (README, tests/farm).
//
// Use: put this file in the Manager's `scripts/` folder and restart it. Plan the batch first on a machine that
// sees the shared folders (`python3 <extension>/farm plan --input PHOTOS --output OUT --chunk 16 ...`: it
// prints the number of chunks), then submit a job of this type with that number. Each task runs
// `farm task --chunk I` (the batch on that chunk's missing photos); a last task writes OUT/summary.json.

const JOB_TYPE = {
  label: "Character from Photo (farm batch)",
  description: "Build characters from the photos of a farm plan: one task per chunk, then a summary",
  settings: [
    { key: "output", type: "string", subtype: "dir_path", required: true,
      description: "The plan's output folder (holds .farm/manifest.json), as the Workers see it" },
    { key: "chunks", type: "int32", required: true, default: 1,
      description: "How many chunks `farm plan` made" },
    { key: "blender", type: "string", required: true, default: "{blender}",
      description: "The Workers' Blender executable (or a command taking the batch's arguments)" },
    { key: "farm_tool", type: "string", subtype: "dir_path", required: true,
      description: "The farm/ folder of the installed extension, beside batch.py" },
    { key: "python", type: "string", required: true, default: "python3",
      description: "Any Python 3.9+ on the Workers" },
  ],
};

function compileJob(job) {
  const s = job.settings;
  const chunkTasks = [];
  for (let i = 0; i < s.chunks; i++) {
    const task = author.Task(`chunk-${i}`, "misc");
    task.addCommand(author.Command("exec", {
      exe: s.python,
      args: [s.farm_tool, "task", "--output", s.output, "--chunk", String(i), "--blender", s.blender],
    }));
    job.addTask(task);
    chunkTasks.push(task);
  }
  const collect = author.Task("collect", "misc");
  collect.addCommand(author.Command("exec", {
    exe: s.python,
    args: [s.farm_tool, "collect", "--output", s.output],
  }));
  for (const task of chunkTasks) {
    collect.addDependency(task);
  }
  job.addTask(collect);
}
