#!/usr/bin/python3
"""Snakemake's --cluster-status command for Slurm: prints running, success or failed for a job id.
A job still queued or running is in squeue; a finished one in the accounting, read with sacct, or
with `sacct -c` from the job completion log where there is no accounting database (the
one-node cluster of scripts/slurm-local)."""
import subprocess
import sys
import time

RUNNING = {"PENDING", "CONFIGURING", "RUNNING", "COMPLETING", "SUSPENDED", "REQUEUED", "RESIZING", "STAGE_OUT"}


def state(cmd):
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        return None
    lines = [line.split("|") for line in done.stdout.split("\n") if line.strip()]
    return lines[-1] if lines else None


def main():
    job = sys.argv[1]
    for _ in range(10):
        q = state(["squeue", "-h", "-j", job, "-o", "%T"])
        if q and q[0].strip() in RUNNING:
            print("running")
            return
        for cmd in (["sacct", "-c", "-n", "-P", "-j", job, "-o", "JobID,State,ExitCode"],
                    ["sacct", "-X", "-n", "-P", "-j", job, "-o", "JobID,State,ExitCode"]):
            s = state(cmd)
            if s and len(s) >= 2 and s[0] == job:
                st = s[1].split()[0]
                print("success" if st == "COMPLETED" else "running" if st in RUNNING else "failed")
                return
        time.sleep(1)  # between squeue dropping the job and the completion log naming it
    print("failed")


if __name__ == "__main__":
    main()
