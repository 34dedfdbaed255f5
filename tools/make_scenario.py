"""Write a disturbance scenario (SPEC §8.2) for any N, penetrations, seed, step and end.

    python tools/make_scenario.py OUT_DIR --n 100 --p-cav 0.1 --seed 1 --step 0.01 --end 900
    python tools/make_scenario.py --paper      # regenerate everything shipped in sumo_scenarios/

netconvert and sumo come from the installed eclipse-sumo wheel (``sumo.SUMO_HOME``), so the
venv need not be on PATH.

The paper family (--paper-p-cav P) sets P_CAV = P_CHV = P, P_AV = P_HV = 0.5 - P.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from platoonctl.core.sampling import Penetration  # noqa: E402
from platoonctl.sumo.scenario import (  # noqa: E402
    ScenarioSpec,
    netconvert_binary,
    write_scenario,
)

#: shipped scenarios: directory -> spec
SHIPPED = {
    **{
        f"paper_p{int(p * 100):02d}": ScenarioSpec(
            n_vehicles=100, **dict(zip(("p_cav", "p_chv", "p_av", "p_hv"),
                                       Penetration.paper(p).as_array().tolist(), strict=True)),
            seed=1, step_length_s=0.01, end_s=900.0, disturbance_start_s=600.0,
        )
        for p in (0.1, 0.2, 0.3, 0.4)
    },
    "default": ScenarioSpec(n_vehicles=30, seed=3, step_length_s=0.1, end_s=240.0,
                            disturbance_start_s=60.0),
    "tiny": ScenarioSpec(n_vehicles=10, seed=2, step_length_s=0.1, end_s=60.0,
                         disturbance_start_s=25.0, road_length_m=25000.0),
    "bench_1000": ScenarioSpec(n_vehicles=1000, seed=4, step_length_s=0.1, end_s=900.0,
                               disturbance_start_s=600.0),
}


def sumo_binary() -> str:
    """sumo of the installed eclipse-sumo wheel (no PATH needed), else PATH's."""
    exe = Path(netconvert_binary()).with_name("sumo")
    return str(exe) if exe.is_file() else "sumo"


def validate(cfg: Path) -> None:
    r = subprocess.run(
        [sumo_binary(), "-c", str(cfg), "-X", "always", "--xml-validation.net", "always", "--end", "0",
         "--no-step-log"], capture_output=True, text=True,
    )
    if r.returncode != 0:
        raise SystemExit(f"{cfg}: SUMO validation failed:\n{r.stderr}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", nargs="?", type=Path, help="output directory")
    ap.add_argument("--paper", action="store_true", help="regenerate all shipped scenarios")
    ap.add_argument("--n", type=int, default=100, help="number of vehicles")
    ap.add_argument("--paper-p-cav", type=float, default=None,
                    help="paper family: P_CAV = P_CHV = P, P_AV = P_HV = 0.5 - P")
    ap.add_argument("--p-cav", type=float, default=0.25)
    ap.add_argument("--p-chv", type=float, default=0.25)
    ap.add_argument("--p-av", type=float, default=0.25)
    ap.add_argument("--p-hv", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=1, help="seed of the type draw")
    ap.add_argument("--sumo-seed", type=int, default=42, help="SUMO --seed written to the cfg")
    ap.add_argument("--step", type=float, default=0.01, help="SUMO step length [s]")
    ap.add_argument("--end", type=float, default=900.0, help="end time [s]")
    ap.add_argument("--disturbance-start", type=float, default=600.0,
                    help="suggested disturbance start for platoonctl run [s]")
    ap.add_argument("--road-length", type=float, default=None, help="road length [m]")
    a = ap.parse_args(argv)
    if a.paper:
        for name, spec in SHIPPED.items():
            cfg = write_scenario(ROOT / "sumo_scenarios" / name, spec)
            validate(cfg)
            print(cfg.relative_to(ROOT))
        return 0
    if a.out is None:
        ap.error("OUT directory required (or --paper)")
    pen = (Penetration.paper(a.paper_p_cav) if a.paper_p_cav is not None
           else Penetration(a.p_cav, a.p_chv, a.p_av, a.p_hv))
    spec = ScenarioSpec(n_vehicles=a.n, p_cav=pen.cav, p_chv=pen.chv, p_av=pen.av, p_hv=pen.hv,
                        seed=a.seed, step_length_s=a.step, end_s=a.end,
                        disturbance_start_s=a.disturbance_start, road_length_m=a.road_length,
                        sumo_seed=a.sumo_seed)
    cfg = write_scenario(a.out, spec)
    validate(cfg)
    print(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
