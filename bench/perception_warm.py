"""The warm perception path (issue 18): the CLI's cold start against a running studio.

    python bench/perception_warm.py [--scenes 3] [--out DIR] [--repeat 3] [--json]

On a few frames of the "packed boxes in a foreign tote" set (structured-light depth + colour,
`twin.perception.synthetic.write_packed_set`), wall time of:

- ``help``: `avstudio perceive --help` in a new process (the CLI's cold start: interpreter,
  imports); ``help_eager``: the same process importing every sub-command's module, as the
  `avstudio` root did before it loaded them on demand;
- ``local``: a full local run, `avstudio perceive --depth ... --color ... --model ... --json`
  (cold start + model building + estimation), per frame;
- ``studio_first`` / ``studio``: `avstudio perceive ... --studio URL` against a real
  `avstudio serve` on a temp data dir: the first call (the studio builds the models) and the
  warm ones after it, per frame;
- ``in_process``: the estimation alone, models built once (what the studio's warm call runs).

Medians in seconds, wall and CPU (user + system: of the CLI process, of the studio process
during a call, of this process for the in-process estimation; CPU seconds move less than wall
time on a loaded machine), and ratios against the cold local run. Nothing is written outside --out
and a temp folder; the studio is stopped at the end.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import resource
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TOKEN = "bench-warm-token"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AVSTUDIO_")}
    return env | {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _run(cmd: list[str]) -> tuple[float, float, subprocess.CompletedProcess]:
    """(wall s, CPU s of the process, result) of one command in a new process."""
    cpu, t = _children_cpu(), time.perf_counter()
    done = subprocess.run(cmd, cwd=REPO, env=_env(), capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[1:5])}... failed: {done.stderr[-1500:]}")
    return wall, _children_cpu() - cpu, done


def _avstudio(*args: str) -> tuple[float, float, subprocess.CompletedProcess]:
    return _run([sys.executable, "-m", "server.cli", *args])


def _eager_import() -> tuple[float, float, subprocess.CompletedProcess]:
    """The old root: every sub-command's module imported before anything runs."""
    code = "import server.cli as c\nfor n in c.SUBCOMMANDS: c.load_command(n)"
    return _run([sys.executable, "-c", code])


def _process_cpu(pid: int) -> float:
    """CPU seconds (user + system, all threads) a running process has used."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _frames(out: Path, n: int, seed: int):
    from twin.perception.bop import iter_images, read_models, split_dir
    from twin.perception.synthetic import write_packed_set

    if not (out / "test").is_dir():
        write_packed_set(out, n, seed=seed)
    images = list(iter_images(split_dir(out)))[:n]
    return images, list(read_models(out).values())


def _scan_args(image) -> list[str]:
    k = image.K
    return [
        "--depth", str(image.depth_path), "--color", str(image.rgb_path),
        "--depth-scale", str(image.depth_scale_m),
        "--intrinsics", f"{k[0, 0]},{k[1, 1]},{k[0, 2]},{k[1, 2]}", "--json",
    ]  # fmt: skip


class _Studio:
    """`avstudio serve` on a temp data dir (no bus, no defaults), until stop()."""

    def __init__(self, data_dir: Path) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = (data_dir.parent / "studio.log").open("wb")
        cmd = [
            sys.executable, "-m", "server.cli", "serve", "--api-port", str(self.port),
            "--viser-port", str(_free_port()), "--data-dir", str(data_dir), "--token", TOKEN,
            "--zenoh-listen", "off", "--no-defaults",
        ]  # fmt: skip
        t = time.perf_counter()
        self.process = subprocess.Popen(
            cmd, cwd=REPO, env=_env(), stdout=self.log, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
        while not self._healthy():
            if self.process.poll() is not None or time.perf_counter() - t > 300:
                self.stop()
                raise RuntimeError(f"avstudio serve did not start (log: {self.log.name})")
            time.sleep(0.2)
        self.start_s = time.perf_counter() - t

    def _healthy(self) -> bool:
        url = f"{self.url}/api/health"
        with contextlib.suppress(OSError), urllib.request.urlopen(url, timeout=2) as r:
            return r.status == 200
        return False

    def stop(self) -> None:
        if self.process.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.process.pid, signal.SIGINT)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)
        self.log.close()


def _in_process(images, models) -> tuple[list[float], list[float]]:
    """(wall, CPU) of the estimation alone per frame, the models built once beforehand."""
    from server.core.perception_cache import PerceptionCache
    from twin.perception.generate import load_observation
    from twin.perception.pipeline import make_estimator

    cache = PerceptionCache()
    parsed = {m.name: (Path(m.path).resolve(), "mm") for m in models}
    folder = Path(models[0].path).resolve().parent
    part_models = list(cache.part_models(parsed, folder).values())
    walls, cpus = [], []
    for image in images:
        k = image.K
        obs = load_observation(
            depth=image.depth_path,
            depth_scale=image.depth_scale_m,
            intrinsics=(k[0, 0], k[1, 1], k[0, 2], k[1, 2]),
            color=image.rgb_path,
        )
        t, cpu = time.perf_counter(), time.process_time()
        make_estimator("auto", color=True).estimate(obs, part_models)
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - cpu)
    return walls, cpus


def _median(values: list[float]) -> float:
    return round(statistics.median(values), 3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--out", default="runs/bench/warm_bop")
    parser.add_argument("--seed", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3, help="--help starts timed")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    images, models = _frames(Path(args.out).resolve(), args.scenes, args.seed)
    tmp = Path(tempfile.mkdtemp(prefix="avstudio-warm-"))
    report: dict = {
        "frames": len(images),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "load_before": os.getloadavg()[0],
    }
    try:
        for key, run in (
            ("help", lambda: _avstudio("perceive", "--help")),
            ("help_eager", _eager_import),
        ):
            runs = [run() for _ in range(args.repeat)]
            report[f"{key}_s"] = _median([r[0] for r in runs])
            report[f"{key}_cpu_s"] = _median([r[1] for r in runs])
        local_models = [a for m in models for a in ("--model", f"{m.name}={m.path}:mm")]
        local, local_cpu, local_est = [], [], []
        for image in images:
            wall, cpu, done = _avstudio("perceive", *_scan_args(image), *local_models)
            local.append(wall)
            local_cpu.append(cpu)
            local_est.append(sum(json.loads(done.stdout)["timings_s"].values()))
        report["local_s"] = _median(local)
        report["local_cpu_s"] = _median(local_cpu)
        report["local_estimation_s"] = _median(local_est)

        data_dir = tmp / "data"
        (data_dir / "models").mkdir(parents=True)
        for m in models:
            shutil.copy(m.path, data_dir / "models" / m.path.name)
        remote_models = [a for m in models for a in ("--model", f"{m.name}={m.path.name}:mm")]
        studio = _Studio(data_dir)
        try:
            report["studio_start_s"] = round(studio.start_s, 2)
            remote = ["--studio", studio.url, "--token", TOKEN, *remote_models]
            calls = []
            for image in [images[0], *images]:  # the first call builds the models
                server_cpu = _process_cpu(studio.process.pid)
                wall, cpu, _ = _avstudio("perceive", *_scan_args(image), *remote)
                calls.append((wall, cpu, _process_cpu(studio.process.pid) - server_cpu))
            first, warm = calls[0], calls[1:]
            report["studio_first_s"] = round(first[0], 3)
            report["studio_first_server_cpu_s"] = round(first[2], 3)
            report["studio_s"] = _median([c[0] for c in warm])
            report["studio_client_cpu_s"] = _median([c[1] for c in warm])
            report["studio_server_cpu_s"] = _median([c[2] for c in warm])
        finally:
            studio.stop()
        walls, cpus = _in_process(images, models)
        report["in_process_s"] = _median(walls)
        report["in_process_cpu_s"] = _median(cpus)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    cold = report["local_s"]
    report["ratios_vs_local"] = {
        k: round(cold / report[k], 1) for k in ("studio_s", "studio_first_s", "in_process_s")
    }
    cold_cpu = report["local_cpu_s"]
    report["cpu_ratios_vs_local"] = {
        "studio (client + server)": round(
            cold_cpu / (report["studio_client_cpu_s"] + report["studio_server_cpu_s"]), 1
        ),
        "in_process": round(cold_cpu / report["in_process_cpu_s"], 1),
    }
    report["load_after"] = os.getloadavg()[0]
    if args.json:
        print(json.dumps(report))
        return
    for key, value in report.items():
        print(f"{key:>20}: {value}")


if __name__ == "__main__":
    main()
