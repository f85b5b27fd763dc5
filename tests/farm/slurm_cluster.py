"""A real one-node Slurm cluster on localhost for the tests: munged, slurmctld and slurmd from Debian's packages.

Everything lives in one temporary folder: its own munge key and socket, ``slurm.conf`` with free ports on
127.0.0.1, state, spool, logs and pid files. The daemons run in the foreground (``-D``, ``-F``), so the
process ids the test holds are the daemons themselves; ``stop`` cancels every job, asks ``scontrol shutdown``
and then ends each daemon it started by its process id (SIGTERM, then SIGKILL), and any job process left
below them, whatever happened before.
Needs root (SlurmUser=root), as CI and the developers' machines run.
"""

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

DAEMONS = ("munged", "slurmctld", "slurmd", "sbatch", "scontrol", "squeue", "sinfo", "scancel")


def missing_tools():
    return [d for d in DAEMONS if shutil.which(d) is None]


def _free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _memory_mb():
    with open("/proc/meminfo") as f:
        kb = int(next(line for line in f if line.startswith("MemTotal")).split()[1])
    return max(1024, kb // 1024 - 512)


CONF = """\
ClusterName=charphototest
SlurmctldHost={host}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={slurmd_port}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket={base}/munge/munge.socket
CredType=cred/munge
StateSaveLocation={base}/state
SlurmdSpoolDir={base}/spool
SlurmctldPidFile={base}/slurmctld.pid
SlurmdPidFile={base}/slurmd.pid
SlurmctldLogFile={base}/slurmctld.log
SlurmdLogFile={base}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/builtin
KillWait=15
MinJobAge=600
MaxArraySize=6
SlurmdTimeout=60
NodeName={host} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem} State=UNKNOWN
PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP
"""


class SlurmCluster:
    def __init__(self, base, cpus=2):
        self.base = Path(base)
        self.cpus = cpus
        self.procs = {}  # name -> Popen, every process this cluster started
        self.conf = self.base / "slurm.conf"
        self.env = dict(os.environ, SLURM_CONF=str(self.conf))

    def _start(self, name, cmd):
        log = open(self.base / f"{name}.stdout", "w")
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            env=self.env)
        log.close()

    def run(self, *cmd, timeout=60, check=True):
        proc = subprocess.run(list(cmd), capture_output=True, text=True, env=self.env, timeout=timeout)
        if check and proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)}: exit {proc.returncode}: {proc.stderr.strip()} {proc.stdout.strip()}")
        return proc

    def start(self, timeout=90):
        b = self.base
        for d in ("munge", "state", "spool"):
            (b / d).mkdir(parents=True, exist_ok=True)
        os.chmod(b / "munge", 0o700)
        key = b / "munge" / "munge.key"
        key.write_bytes(os.urandom(1024))
        os.chmod(key, 0o400)
        self._start("munged", ["munged", "-F", "--force", f"--socket={b}/munge/munge.socket", f"--key-file={key}",
                               f"--pid-file={b}/munge/munged.pid", f"--log-file={b}/munge/munged.log",
                               f"--seed-file={b}/munge/munged.seed"])
        self._wait(lambda: (b / "munge" / "munge.socket").exists(), 20, "munged did not open its socket")
        host = socket.gethostname().split(".")[0]
        ctld_port, slurmd_port = _free_ports(2)
        self.conf.write_text(CONF.format(host=host, base=b, ctld_port=ctld_port, slurmd_port=slurmd_port,
                                         cpus=self.cpus, mem=_memory_mb()))
        self._start("slurmctld", ["slurmctld", "-D", "-i", "-f", str(self.conf)])
        self._start("slurmd", ["slurmd", "-D", "-f", str(self.conf)])

        def idle():
            p = self.run("sinfo", "-h", "-o", "%T", check=False)
            return p.returncode == 0 and p.stdout.strip() in ("idle", "mixed", "allocated")

        self._wait(idle, timeout, "the node did not come up idle")

    def _wait(self, ok, timeout, what):
        t0 = time.time()
        while time.time() - t0 < timeout:
            for name, p in self.procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{name} exited ({p.returncode}): {self.logs()}")
            if ok():
                return
            time.sleep(0.5)
        raise RuntimeError(f"{what} in {timeout} s: {self.logs()}")

    def logs(self):
        text = []
        for f in sorted(self.base.glob("*.log")) + sorted(self.base.glob("*.stdout")):
            text.append(f"--- {f.name}\n" + f.read_text(errors="replace")[-2000:])
        return "\n".join(text)

    def descendants(self):
        """Processes this cluster's daemons started (slurmstepd and the jobs below it): they carry this
        cluster's SLURM_CONF in their environment, which nothing else on the machine has."""
        mark = f"SLURM_CONF={self.conf}".encode()
        own = {os.getpid()} | {p.pid for p in self.procs.values()}
        pids = []
        for d in Path("/proc").iterdir():
            if not d.name.isdigit() or int(d.name) in own:
                continue
            try:
                if mark in (d / "environ").read_bytes().split(b"\0"):
                    pids.append(int(d.name))
            except OSError:
                continue
        return pids

    def stop(self):
        """Cancel the jobs and wait for them, shut the daemons down, then end by its id each process started
        here: the daemons, and any job step that outlived them (slurmstepd survives its slurmd)."""
        if "slurmctld" in self.procs and self.procs["slurmctld"].poll() is None:
            try:
                self.run("scancel", "--full", "-u", "root", timeout=20, check=False)
                t0 = time.time()
                while time.time() - t0 < 40 and self.run("squeue", "-h", timeout=20, check=False).stdout.strip():
                    time.sleep(1)
                self.run("scontrol", "shutdown", timeout=20, check=False)
            except subprocess.TimeoutExpired:
                pass
        for name in ("slurmd", "slurmctld", "munged"):
            p = self.procs.get(name)
            if p is None:
                continue
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        for sig in (signal.SIGTERM, signal.SIGKILL):
            left = self.descendants()
            for pid in left:
                try:
                    os.kill(pid, sig)
                except OSError:
                    pass
            if left:
                time.sleep(3)
