#!/usr/bin/python3
"""Snakemake's --cluster command for Slurm (lungplan cohort --slurm): submits one job script with
the rule's threads, memory (resources.mem_mb) and time (resources.runtime, minutes) and prints
Slurm's job id, which status.py then follows. Logs go to .cohort/slurm/<rule>-<jobid>.log (a pipeline
stage's job: <stage>-<jobid>)."""
import subprocess
import sys
from pathlib import Path

from snakemake.utils import read_job_properties


def main():
    script = sys.argv[-1]
    job = read_job_properties(script)
    res = job.get("resources", {})
    # The pipeline stages share one generic rule: their jobs are named by the stage it runs.
    rule = job.get("wildcards", {}).get("stage") if job.get("rule") == "stage" else None
    rule = rule or job.get("rule", "job")
    logs = Path(".cohort/slurm")
    logs.mkdir(parents=True, exist_ok=True)
    cmd = ["sbatch", "--parsable", f"--job-name=lungplan-{rule}", f"--cpus-per-task={job.get('threads', 1)}",
           f"--mem={int(res.get('mem_mb', 1000))}M", f"--time={max(1, int(res.get('runtime', 60)))}",
           f"--output={logs}/{rule}-%j.log", script]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        sys.exit(f"submit.py: sbatch failed ({done.returncode}): {done.stderr.strip()}")
    print(done.stdout.strip().split(";")[0])


if __name__ == "__main__":
    main()
