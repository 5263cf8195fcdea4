"""The people count's classifier, trained offline on recordings labelled only by how many people were in.

    python -m pcc.models.people --out models/pretrained/people.npz      (the shipped one; docs/people.md)

No positions: a training window's label is the number of people in the room, which an installer
can give without any positioning system ("now two of us walk for two minutes"). What it learns
from is `pcc.runtime.people.window_features` of the residual against each recording's own empty
room, the chart's input, exactly as the gateway computes it (`PeopleCounter`).

The simulated training set (`simulate_set`): one recording per session (seeded days in
the office, none of the bench's; every second one in the office at its lively end,
`office-lively`, issue 33), the labelled walker and one or two others coming and going, so
that windows hold one, two and three people. Every walker is P0 with a body and a pace drawn
around P0's (`body_variant`: radius, height, reflectivity, speed), and every window's residual is
scaled by a drawn gain (`gain_sigma`): the classifier is to learn the residual's shape, not how
strong one particular body's echo is. P1 and P2, on whom the bench tests, are never simulated here.

The classifier is a logistic regression (torch, full batch, L-BFGS with an L2 penalty): with
1261 features and a few tens of thousands of windows a bigger model had nothing to add on held-out
sessions (docs/people.md "What was tried").
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import click
import numpy as np

from pcc.constants import LINKS, WINDOW_TAPS
from pcc.runtime.background import align_reports, empty_room_background, residual_magnitude
from pcc.runtime.people import TWO_OR_MORE, CountModel, window_features, window_means

#: 0.25 s at 40 Hz: with 48 sessions and the stronger penalty, right in more seconds than 0.5 s and
#: a change reported 0.15 s sooner (docs/people.md "What was tried")
WINDOW_FRAMES = 10
STEP_FRAMES = 10  # a training window every 0.25 s
EMPTY_ROOM_S = 10.0  # the empty room measured as an installer would (POST /occupancy/background)


@dataclass(frozen=True)
class TrainingSet:
    """What the trainer needs of one session: its recording, its empty room, who was in."""

    session: int
    seed: int
    minutes: float = 5.0
    others: int = 1
    absent_fraction: float = 0.35
    others_absent_fraction: float = 0.5
    scenario: str = "office"  # the room: "office-lively" is the same office at the lively end (issue 33)


@dataclass
class PeopleTrainConfig:
    sets: list[TrainingSet] = field(default_factory=list)
    window_frames: int = WINDOW_FRAMES
    step_frames: int = STEP_FRAMES
    gain_sigma: float = 0.5  # log-normal gain drawn per window (natural log units)
    gain_draws: int = 3  # each window is seen this many times, each with its own gain
    l2: float = 3e-2  # penalty on the mean log-loss (1e-3 fitted the training days' rooms: docs/people.md)
    seed: int = 0
    jobs: int = 1
    #: this share of the windows is seen with the door's taps left out, as the gateway leaves out
    #: what the installer declared moves by itself (`CountModel.ignoring`)
    ignored_share: float = 0.5


#: every LIVELY_EVERY-th training session is simulated in the lively office (liveliness 1, its
#: diffuse tail): trained on the office alone, the count called one walker two in most of a lively
#: room's seconds, and the gateway then withheld the chart (issue 33, docs/people.md)
LIVELY_EVERY = 2


def default_sets(n_sessions: int = 12, minutes: float = 5.0, first_session: int = 10,
                 lively_every: int = LIVELY_EVERY) -> list[TrainingSet]:
    """Sessions `first_session`.. (the bench uses 1-7), every third one with two others (three
    people), every `lively_every`-th one (0: none) in the lively office."""
    return [TrainingSet(session=s, seed=200 + s, minutes=minutes, others=2 if k % 3 == 2 else 1,
                        scenario="office-lively" if lively_every and k % lively_every == lively_every - 1 else "office")
            for k, s in enumerate(range(first_session, first_session + n_sessions))]


def body_variant(person, rng: np.random.Generator):
    """`person` with a body and a pace drawn around its own: radius scaled by 0.7-1.35, height by
    0.85-1.15, reflectivity by 0.5-1.8, walking speed by 0.8-1.25 (stride with its square root).
    Wider than the cast (P1 and P2 lie inside, not at its corners): the classifier must not learn
    one body's echo, which it did with narrower draws (docs/people.md "What was tried")."""
    body = person.body.model_copy(update={
        "radius_m": person.body.radius_m * rng.uniform(0.7, 1.35),
        "height_m": min(2.2, person.body.height_m * rng.uniform(0.85, 1.15)),
        "rcs_m2": person.body.rcs_m2 * rng.uniform(0.5, 1.8),
    })
    pace = rng.uniform(0.8, 1.25)
    gait = person.gait.model_copy(update={"preferred_speed_mps": person.gait.preferred_speed_mps * pace,
                                          "stride_length_m": person.gait.stride_length_m * np.sqrt(pace)})
    return person.model_copy(update={"body": body, "gait": gait, "name": f"{person.name}~"})


def residuals(cir: np.ndarray, fp_index: np.ndarray, background: np.ndarray, first_path_tap: int,
              chunk: int = 2000) -> np.ndarray:
    """(N, L, T) reports -> (N, L, T) float32 `|aligned - background|`, chunk by chunk (memory)."""
    out = np.empty(cir.shape, np.float32)
    for a in range(0, len(cir), chunk):
        out[a: a + chunk] = residual_magnitude(align_reports(cir[a: a + chunk], fp_index[a: a + chunk], first_path_tap),
                                               background)
    return out


def labelled_windows(residual: np.ndarray, people: np.ndarray, window_frames: int,
                     step_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Window means (every `step_frames`) of the windows with the same count throughout and
    someone in, and their labels: 1 for one person, 2 for two or more."""
    means = window_means(residual, window_frames)[::step_frames]
    counts = np.minimum(np.asarray(people, np.int64), TWO_OR_MORE)
    cs = np.concatenate([[0], np.cumsum(np.abs(np.diff(counts)) > 0)])  # changes before each frame
    starts = np.arange(0, len(counts) - window_frames + 1)[::step_frames]
    pure = cs[starts + window_frames - 1] == cs[starts]
    label = counts[starts]
    keep = pure & (label >= 1)
    return means[keep].astype(np.float32), label[keep]


def simulate_set(spec: TrainingSet, window_frames: int = WINDOW_FRAMES,
                 step_frames: int = STEP_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """One session's labelled windows (simulated: body variants of P0, module docstring)."""
    return labelled_windows(*simulate_residuals(spec), window_frames, step_frames)


def simulate_residuals(spec: TrainingSet) -> tuple[np.ndarray, np.ndarray]:
    """One session's per-frame residual (N, L, T) against its own empty room and its people (N,):
    what the windows are cut from (bench/compare_people_count.py caches these to try windows)."""
    from pcc.simulator import load_person, simulate_recording

    rng = np.random.default_rng([spec.seed, 0x9E0])
    p0 = load_person("P0")
    walker = body_variant(p0, rng)
    others = [body_variant(p0, rng) for _ in range(spec.others)]
    rec = simulate_recording(spec.scenario, walker, minutes=spec.minutes, seed=spec.seed, pdr=False, session=spec.session,
                             others=spec.others, absent_fraction=spec.absent_fraction,
                             others_absent_fraction=spec.others_absent_fraction, other_people=others)
    empty = simulate_recording(spec.scenario, None, minutes=EMPTY_ROOM_S / 60, seed=spec.seed + 1000, pdr=False,
                               session=spec.session)
    tap = rec.meta.first_path_tap
    background = empty_room_background(align_reports(empty.cir, empty.extras["fp_index"], tap))
    return residuals(rec.cir, rec.extras["fp_index"], background, tap), rec.people


def fit_logistic(x: np.ndarray, y: np.ndarray, *, l2: float, seed: int = 0, max_iter: int = 200) -> tuple[np.ndarray, float]:
    """Weights and bias of P(y = 1 | x) for standardised features (torch, L-BFGS)."""
    import torch

    torch.manual_seed(seed)
    xt = torch.as_tensor(x, dtype=torch.float32)
    yt = torch.as_tensor(y, dtype=torch.float32)
    w = torch.zeros(x.shape[1], requires_grad=True)
    b = torch.zeros(1, requires_grad=True)
    opt = torch.optim.LBFGS([w, b], lr=1.0, max_iter=max_iter, history_size=20, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(xt @ w + b, yt) + 0.5 * l2 * (w * w).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach().numpy().astype(np.float64), float(b.detach())


def door_taps(scenario: str = "office") -> np.ndarray | None:
    """(L, T) bool: the taps the scenario's door reaches as it swings (what an installer declares in
    `presence_ignore_areas_m`; pcc.runtime.presence.area_taps), None without a door."""
    from shapely.geometry import Polygon

    from pcc.runtime.presence import area_taps
    from pcc.simulator import load_scenario

    scen = load_scenario(scenario)
    if scen.door is None:
        return None
    node = {n.id: (n.x, n.y, n.z) for n in scen.node_infos}
    ends = [(node[int(a)], node[int(b)]) for a, b in (link.split("-") for link in scen.links)]
    return area_taps([Polygon(scen.door.swept_area())], ends, n_taps=WINDOW_TAPS, first_path_tap=scen.radio.first_path_tap)


def train_count_model(windows: Sequence[tuple[np.ndarray, np.ndarray]], cfg: PeopleTrainConfig,
                      links: Sequence[str] = LINKS, n_taps: int = WINDOW_TAPS,
                      ignored: np.ndarray | None = None) -> CountModel:
    """Windows (means, labels) of several sessions -> the count model (each window drawn
    `gain_draws` times with its own gain; a share `ignored_share` of them with the taps `ignored`
    left out, their features at the mean, as `CountModel.ignoring` leaves them out)."""
    rng = np.random.default_rng([cfg.seed, 0x6A1])
    feats, labels, masked = [], [], []
    use_mask = ignored is not None and np.any(ignored) and cfg.ignored_share > 0
    for means, label in windows:
        for _ in range(cfg.gain_draws):
            gain = np.exp(rng.normal(0.0, cfg.gain_sigma, (len(means), 1, 1))) if cfg.gain_sigma > 0 else 1.0
            pick = rng.uniform(size=len(means)) < cfg.ignored_share if use_mask else np.zeros(len(means), bool)
            f = window_features(means * gain)
            if pick.any():
                f[pick] = window_features(means[pick] * (gain[pick] if np.ndim(gain) else gain), ignored)
            feats.append(f)
            masked.append(pick)
            labels.append(label == TWO_OR_MORE)
    x, y, pick = np.concatenate(feats), np.concatenate(labels).astype(np.float32), np.concatenate(masked)
    mean, scale = x[~pick].mean(axis=0), x[~pick].std(axis=0) + 1e-3
    if pick.any():  # the left-out taps' features at the mean: no evidence, as in the gateway
        cols = np.flatnonzero(np.concatenate([np.asarray(ignored, bool).reshape(-1), [False]]))
        x[np.ix_(np.flatnonzero(pick), cols)] = mean[cols]
    w, b = fit_logistic((x - mean) / scale, y, l2=cfg.l2, seed=cfg.seed)
    n1, n2 = int((y == 0).sum() // cfg.gain_draws), int((y == 1).sum() // cfg.gain_draws)
    training = {"sets": [asdict(s) for s in cfg.sets], "window_frames": cfg.window_frames,
                "step_frames": cfg.step_frames, "gain_sigma": cfg.gain_sigma, "gain_draws": cfg.gain_draws,
                "l2": cfg.l2, "seed": cfg.seed, "ignored_share": cfg.ignored_share if use_mask else 0.0,
                "ignored_taps": int(np.sum(ignored)) if use_mask else 0, "windows_one": n1, "windows_two_or_more": n2,
                "trained_t": time.time()}
    return CountModel(links=tuple(links), n_taps=int(n_taps), window_frames=cfg.window_frames, mean=mean, scale=scale,
                      weights=w, bias=b, training=training)


def iter_windows(cfg: PeopleTrainConfig) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The training sets' windows, simulated in `cfg.jobs` processes."""
    args = [(s, cfg.window_frames, cfg.step_frames) for s in cfg.sets]
    if cfg.jobs <= 1:
        for a in args:
            yield simulate_set(*a)
        return
    with ProcessPoolExecutor(cfg.jobs) as pool:
        yield from pool.map(_simulate_set_args, args)


def _simulate_set_args(args) -> tuple[np.ndarray, np.ndarray]:
    return simulate_set(*args)


def _parse_sessions(text: str) -> Iterable[int]:
    a, _, b = text.partition("-")
    return range(int(a), int(b or a) + 1)


@click.command()
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False, path_type=Path), help="count model (.npz)")
@click.option("--sessions", default="10-57", show_default=True, help="simulated sessions A-B to train on (the bench uses 1-7)")
@click.option("--minutes", type=float, default=5.0, show_default=True, help="minutes per session")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--jobs", type=int, default=1, show_default=True, help="sessions simulated at once")
def main(out: Path, sessions: str, minutes: float, seed: int, jobs: int) -> None:
    """Simulate the count-labelled training set and fit the people count's classifier."""
    ids = list(_parse_sessions(sessions))
    cfg = PeopleTrainConfig(sets=default_sets(len(ids), minutes, ids[0]), seed=seed, jobs=jobs)
    t0 = time.perf_counter()
    windows = list(iter_windows(cfg))
    model = train_count_model(windows, cfg, ignored=door_taps())
    model.save(out)
    summary = {"out": str(out), "windows_one": model.training["windows_one"],
               "windows_two_or_more": model.training["windows_two_or_more"], "seconds": round(time.perf_counter() - t0, 1)}
    click.echo(json.dumps(summary))


if __name__ == "__main__":
    main()
