"""Bake a show: the offline run, the fit of each joint's stream, its check, and the C sources written to a folder.

Data form: a `Baked` holds the rig's `JointTicks`, the raw goal ticks ``(T, J)`` float of the offline run and
one encoded stream (bytes) per joint. `write_sources` fills the templates in ``controller/bake/c/`` (real C
files, compiled by the tests; the show data and rig constants are the only generated text) for a target.

The fit (controller/bake/fit.py): each joint's stream is fitted so that the board's integer limiter, held to the
rig's limits in every phase, passes every decoded tick unchanged, and the stream checked through that limiter
exactly as the C core runs it: every tick within `fit.VERIFY_TICKS` of the offline run, so its goal rounds to
within one tick of the Python player's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.bake.fit import fit_joint
from controller.bake.fixed import JointTicks, host_follow_q16, joint_ticks, watchdog_units
from controller.bake.offline import raw_goal_ticks, raw_target_ticks
from controller.dynamixel.tables import CONTROL_TABLES, Item
from kinematics import ConfigError

C_DIR = Path(__file__).parent / "c"
TARGETS = ("posix", "opencr", "esp32")
#: Program flash left for the show data: OpenCR's STM32F746 has 1 MB (the sketch, the Arduino core and the
#: player take ~100 kB); an ESP32's default app partition is 1.25 MB (the Arduino core and WiFi-less sketch
#: ~300 kB). A host has room for anything.
FLASH_FOR_DATA = {"opencr": 1024 * 1024 - 128 * 1024, "esp32": 1280 * 1024 - 320 * 1024, "posix": None}
CORE_FILES = ("player.h", "player.c")
SKETCH = "puppetrig_show"
TABLE_ITEMS = (Item.TORQUE_ENABLE, Item.RETURN_DELAY_TIME, Item.OPERATING_MODE, Item.DRIVE_MODE,
               Item.MIN_POSITION_LIMIT, Item.MAX_POSITION_LIMIT, Item.PROFILE_VELOCITY,
               Item.PROFILE_ACCELERATION, Item.BUS_WATCHDOG, Item.GOAL_POSITION, Item.PRESENT_POSITION)


@dataclass(frozen=True)
class Baked:
    """A show ready to write: its rig's joints in ticks, the offline goals and one stream per joint."""

    show: object
    joints: list[JointTicks]       # the rig's limits exactly: the player holds every phase to them
    raw_ticks: np.ndarray  # (T, J) float
    streams: list[bytes]

    @property
    def n_ticks(self) -> int:
        return self.raw_ticks.shape[0]

    @property
    def data_bytes(self) -> int:
        return sum(len(s) for s in self.streams)

    @property
    def bytes_per_servo_minute(self) -> float:
        minutes = self.n_ticks * self.show.rig.dt / 60.0
        return self.data_bytes / max(len(self.streams), 1) / max(minutes, 1e-9)


def bake(show) -> Baked:
    """Run the show offline and fit every joint's stream (the check passed, or a ConfigError)."""
    rig = show.rig
    if len(rig.bus_names) > 1:  # its servo IDs repeat across the buses, and the board has one
        raise ConfigError([f"{show.path.name}: rig: the baked player drives one bus, and rig {rig.name} has "
                           f"{len(rig.bus_names)} ({', '.join(rig.bus_names)}); bake a show of a one-bus rig"])
    raw, targets = raw_goal_ticks(show), raw_target_ticks(show)
    joints, follows, streams = joint_ticks(rig), host_follow_q16(rig), []
    for j, joint in enumerate(joints):
        try:
            stream = fit_joint(raw[:, j], targets[:, j], joint, follows[j])
        except ConfigError as exc:
            raise ConfigError([f"{show.path.name}: joint {rig.joints[j].name}: {str(exc).split(': ', 1)[1]}; "
                               "slow the show down where it rides this joint's limits (puppetrig check shows "
                               "where), or report it"]) from None
        streams.append(stream)
    return Baked(show=show, joints=joints, raw_ticks=raw, streams=streams)


def check_fits(baked: Baked, target: str) -> None:
    """Refuse (ConfigError) a show whose data will not fit the target's flash."""
    room = FLASH_FOR_DATA[target]
    if room is not None and baked.data_bytes > room:
        raise ConfigError([f"{baked.show.path.name}: the baked show takes {baked.data_bytes / 1024:.0f} kB, more "
                           f"than the {room / 1024:.0f} kB of flash {target} has for show data; "
                           "bake a shorter section or use a board with more flash"])


# --- the sources ------------------------------------------------------------------------------------------
def _fill(template: str, values: dict[str, str]) -> str:
    text = template
    for key, value in values.items():
        text = text.replace(f"@{key}@", value)
    left = re.findall(r"@[A-Z_0-9]+@", text)
    if left:
        raise ValueError(f"template placeholders not filled: {sorted(set(left))}")
    return text


def _table(rig) -> str:
    models = {j.servo.model.name for j in rig.joints}
    addresses = {tuple(CONTROL_TABLES[m][item].address for item in TABLE_ITEMS) for m in models}
    if len(addresses) != 1:
        raise ConfigError([f"{rig.path.name}: servos: the baked player drives one control table; "
                           f"models {sorted(models)} differ in it"])
    return ", ".join(str(a) for a in addresses.pop())


def _c_string(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9 _.\-]", "_", text)


def show_data_source(baked: Baked, trigger: str = "always", loop: bool = False) -> str:
    """The text of show_data.c: the joints' constants, the streams and the show's settings."""
    show, rig = baked.show, baked.show.rig
    stream = b"".join(baked.streams)
    offsets = np.cumsum([0] + [len(s) for s in baked.streams]).tolist()
    rows = [",".join(str(b) for b in stream[k:k + 24]) for k in range(0, len(stream), 24)]
    kind, _, pin = trigger.partition(":")
    fields = ("id", "lo_q16", "hi_q16", "smax_q16", "hs_q16", "follow_q16", "limit_lo", "limit_hi",
              "profile_velocity")
    return _fill((C_DIR / "show_data.c.in").read_text(), {
        "NAME": _c_string(show.name), "SHOW_FILE": _c_string(show.path.name), "RIG_FILE": _c_string(rig.path.name),
        "JOINT_NAMES": ", ".join(_c_string(n) for n in rig.joint_names), "TABLE": _table(rig),
        "N_JOINTS": str(rig.n_joints), "N_OFFSETS": str(rig.n_joints + 1),
        "JOINTS": ",\n".join("    {" + ", ".join(str(getattr(j, f)) for f in fields) + "}" for j in baked.joints),
        "STREAM_BYTES": str(max(len(stream), 1)), "STREAM": ",\n".join(rows) or "0",
        "OFFSETS": ", ".join(f"{o}u" for o in offsets), "N_TICKS": str(baked.n_ticks),
        "DT_US": str(round(rig.dt * 1e6)), "ON_STOP": f"PR_ON_STOP_{rig.on_stop.upper()}",
        "ON_FAULT": f"PR_ON_FAULT_{rig.on_fault.upper()}", "TRIGGER": f"PR_TRIGGER_{kind.upper()}",
        "TRIGGER_PIN": str(int(pin) if pin else -1), "LOOP": "1" if loop else "0",
        "BAUD": str(int(rig.bus_baudrate)), "WATCHDOG": str(watchdog_units())})


def build_command(out: Path) -> str:
    """The host build of the POSIX player in `out`."""
    files = " ".join(str(out / f) for f in ("player.c", "posix_main.c", "show_data.c"))
    return f"cc -std=c99 -Wall -Wextra -Werror -O2 -o {out / SKETCH} {files}"


def write_sources(baked: Baked, out: Path, target: str, trigger: str = "always", loop: bool = False) -> list[Path]:
    """Write the player for `target` into the folder `out` (made if missing); the files written."""
    from kinematics.files import write_atomic

    out = Path(out)
    where = out if target == "posix" else out / SKETCH
    where.mkdir(parents=True, exist_ok=True)
    texts = {name: (C_DIR / name).read_text() for name in CORE_FILES}
    texts["show_data.c"] = show_data_source(baked, trigger, loop)
    if target == "posix":
        texts["posix_main.c"] = (C_DIR / "posix_main.c").read_text()
    else:
        texts[f"{SKETCH}.ino"] = (C_DIR / f"{target}.ino").read_text()
    readme = (C_DIR / "README.md.in").read_text()
    texts["README.md"] = _fill(readme, {
        "NAME": baked.show.name, "TARGET": target, "TRIGGER": trigger, "LOOP": "yes" if loop else "no",
        "BUILD": build_command(Path(".")), "BYTES": str(baked.data_bytes), "SKETCH": SKETCH})
    written = []
    for name, text in texts.items():
        path = (out if name == "README.md" else where) / name
        write_atomic(path, text)
        written.append(path)
    return written
