"""``fix ID group sinter/supply``: the SPS power supply driving a ``sinter/electric`` fix.

Syntax (keywords in any order)::

    fix ID group sinter/supply electric EFIX current v_I|pid | voltage v_V|pid &
        [max_current IMAX] [max_voltage VMAX] [pulse ON OFF] [polarity v_S] &
        [sensor group G | sensor wall W | sensor tooling NAME] [setpoint v_T] [kp KP] [ki KI] [kd KD] &
        [tooling TOOL] [warn_rate R]

- ``current v_I`` (A) / ``voltage v_V`` (V): the programme, an equal-style variable (ramps, holds,
  reversals: a negative value is reversed polarity), evaluated at the start of each window. With
  model zohdi ``current v_J`` is the electrodes' J* (A/m^2, all electrodes), ``voltage`` is not
  defined. ``pid`` instead: the temperature controller sets it (fixes/supply.py).
- ``max_current`` (A), ``max_voltage`` (V), > 0: compliance; the supply never exceeds either, with
  the load's resistance of the last solve (coupling.csv ``supply_limit``: 0 none, 1 current, 2
  voltage). A PID needs the limit of its own unit (its output range).
- ``pulse ON OFF`` (s): pulsed DC from t = 0; the window is capped at the next edge.
- ``polarity v_S``: the sign of v_S (+1/-1) multiplies the output (reversed polarity).
- ``sensor group G``: the mean temperature of group G (a thermocouple in the powder);
  ``sensor wall W``: of the particles touching wall fix W (a pyrometer on a punch face);
  ``sensor tooling NAME``: the temperature of a tooling element (a pyrometer on the die).
- ``tooling TOOL``: the supply feeds the circuit of ``fix TOOL sinter/tooling`` (punches in series,
  the die in parallel with the powder); compliance then acts on the whole circuit's resistance and
  the electric fix carries the powder's share of the current (model kirchhoff).
- ``setpoint v_T`` (K): the programme (e.g. 100 K/min to 1273 K, hold), gains ``kp`` (A/K or
  V/K), ``ki`` (per K s), ``kd`` (times s/K), >= 0, at least one > 0.
- ``warn_rate R`` (K/s, default 1e4): a warning when a particle heats faster than R in a window
  (real SPS: 1-20 K/s), with the supply's numbers -- an absurd supply is never silent.

Runs once per accepted window, after sinter/electric solved at the accepted state: reads the
sensor, sets the electric fix's command for the next window (``current``/``voltage`` of its line
is the first window's only) and re-solves when it changed, so the accepted state's current and
Joule heat are the next window's. coupling.csv: supply_current (A), supply_voltage (V),
supply_power (W), supply_limit, supply_on, supply_sensor (K), supply_setpoint (K).
summary.json: supply_energy (J, the trapezoid of the power over windows, as sinter/thermal meters
its heat input), supply_limited_windows, supply_heating_rate_max (K/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coupler import api
from coupler.arrays import global_sum
from fixes.base import SinterFix
from fixes.fix_soften import group_members_by_tag, in_group
from fixes.supply import CURRENT_LIMIT, NO_LIMIT, VOLTAGE_LIMIT, Pulse, PIDState, TemperaturePID, comply, electrical_state
from fixes.tooling import solve_circuit

DEFAULT_WARN_RATE = 1e4   # K/s


@dataclass
class SupplyParams:
    """The keywords of ``fix ID group sinter/supply`` (module docstring).

    Parameters
    ----------
    electric : str
        The sinter/electric fix ID.
    mode : {"current", "voltage"}
    programme : str, optional
        The command variable; None for ``pid``.
    max_current, max_voltage : float
        A, V (inf: no limit).
    pulse : tuple of float, optional
        (on, off) in s.
    polarity : str, optional
        Variable name.
    sensor : tuple of str, optional
        ("group", G) or ("wall", W).
    setpoint : str, optional
        Variable name (K).
    kp, ki, kd : float
        PID gains.
    warn_rate : float
        K/s.
    tooling : str, optional
        The sinter/tooling fix ID.
    """

    electric: str | None = None
    mode: str | None = None
    programme: str | None = None
    max_current: float = math.inf
    max_voltage: float = math.inf
    pulse: tuple | None = None
    polarity: str | None = None
    sensor: tuple | None = None
    setpoint: str | None = None
    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0
    warn_rate: float = DEFAULT_WARN_RATE
    tooling: str | None = None

    @property
    def pid(self) -> bool:
        return self.mode is not None and self.programme is None

    def validate(self, kw) -> None:
        """Required keywords and their combinations (raise through ``kw.error``)."""
        if self.electric is None:
            raise kw.error("missing keyword electric (the sinter/electric fix ID)")
        if self.mode is None:
            raise kw.error("missing keyword current v_I|pid or voltage v_V|pid")
        if self.pid:
            if self.sensor is None or self.setpoint is None:
                raise kw.error("a pid supply needs 'sensor group G|wall W' and 'setpoint v_T'")
            if self.kp == 0.0 and self.ki == 0.0 and self.kd == 0.0:
                raise kw.error("a pid supply needs a gain: kp, ki or kd > 0")
            limit = self.max_current if self.mode == "current" else self.max_voltage
            if not math.isfinite(limit):
                raise kw.error(f"a pid supply in {self.mode} mode needs max_{self.mode} (its output range)")
        elif self.sensor is not None or self.setpoint is not None or (self.kp, self.ki, self.kd) != (0, 0, 0):
            raise kw.error(f"sensor/setpoint/kp/ki/kd belong to '{self.mode} pid'")


class SupplyFix(SinterFix):
    style = "supply"
    Params = SupplyParams
    #: (keyword, argument, physical dimension) of every number it reads (coupler/units.py)
    keyword_units = (("current", "v_I", "current"), ("current (model zohdi)", "v_J", "current density"),
                     ("voltage", "v_V", "voltage"), ("max_current", "IMAX", "current"),
                     ("max_voltage", "VMAX", "voltage"), ("pulse", "ON OFF", "time"),
                     ("setpoint", "v_T", "temperature"), ("kp (current pid)", "KP", "current per temperature"),
                     ("ki (current pid)", "KI", "current per temperature time"),
                     ("kd (current pid)", "KD", "current time per temperature"),
                     ("kp (voltage pid)", "KP", "voltage per temperature"),
                     ("ki (voltage pid)", "KI", "voltage per temperature time"),
                     ("kd (voltage pid)", "KD", "voltage time per temperature"),
                     ("warn_rate", "R", "temperature rate"), ("polarity", "v_S", "1"))
    provides = ("supply",)
    # after sinter/electric (it re-solves with the new command), before sinter/thermal (which
    # uses "supply"): the accepted state's Joule heat is then the one of the next window
    needs = ("current",)
    mask = api.SETUP | api.BEGIN_RUN | api.ACCEPT | api.MAX_WINDOW
    columns = (api.Column("supply_current", "{:>10.4g}", "I_supply", "A"), api.Column("supply_voltage", unit="V"),
               api.Column("supply_power", unit="W"), api.Column("supply_limit"), api.Column("supply_on"),
               api.Column("supply_sensor", "{:>9.5g}", "T_sensor", "K"), api.Column("supply_setpoint", unit="K"))
    outputs = (api.Output("supply_energy", "J", "electrical energy delivered"),
               api.Output("supply_limited_windows", "", "windows at a compliance limit"),
               api.Output("supply_heating_rate_max", "K/s", "fastest particle heating in a window"))
    global_vector = (api.Global("current", "A", "the supply's current (model zohdi: J* in A/m^2)"),
                     api.Global("voltage", "V", "the supply's voltage (NaN for model zohdi)"),
                     api.Global("power", "W", "electrical power"),
                     api.Global("sensor", "K", "the PID's sensor temperature (NaN without a sensor)"),
                     api.Global("setpoint", "K", "the PID's setpoint (NaN without a PID)"),
                     api.Global("limit", "", "0 none, 1 current, 2 voltage: the compliance limit acting"))
    hint = "fix ID all sinter/supply ..."

    def parse(self, kw) -> None:
        p = self.params
        while kw.more():
            word = kw.keyword()
            if word == "electric":
                p.electric = kw.next_word("electric fix ID")
            elif word in ("current", "voltage"):
                if p.mode is not None:
                    raise kw.error("give one of current or voltage")
                p.mode = word
                p.programme = None if kw.peek() == "pid" else kw.variable(word)
                if p.programme is None:
                    kw.next_word("pid")
            elif word == "max_current":
                p.max_current = kw.float("max_current", 0.0, low_open=True)
            elif word == "max_voltage":
                p.max_voltage = kw.float("max_voltage", 0.0, low_open=True)
            elif word == "pulse":
                p.pulse = (kw.float("pulse on time", 0.0, low_open=True), kw.float("pulse off time", 0.0))
            elif word == "polarity":
                p.polarity = kw.variable("polarity")
            elif word == "tooling":
                p.tooling = kw.next_word("tooling fix ID")
            elif word == "sensor":
                kind = kw.choice("sensor", ("group", "wall", "tooling"))
                p.sensor = (kind, kw.next_word(f"sensor {kind} ID"))
            elif word == "setpoint":
                p.setpoint = kw.variable("setpoint")
            elif word in ("kp", "ki", "kd"):
                setattr(p, word, kw.float(word, 0.0))
            elif word == "warn_rate":
                p.warn_rate = kw.float("warn_rate", 0.0, low_open=True)
            else:
                raise kw.unknown(word)

    def init(self) -> None:
        self.walls = (self.sensor[1],) if self.sensor and self.sensor[0] == "wall" else ()
        output_max = self.max_current if self.mode == "current" else self.max_voltage
        self.pid_law = TemperaturePID(self.kp, self.ki, self.kd, output_max) if self.params.pid else None
        self.pulse_train = Pulse(*self.pulse) if self.pulse else None
        self.members = None
        self.electric_fix = self.tooling_fix = None
        self.command = 0.0
        self.limit = NO_LIMIT
        self.on = True
        self.sensor_value = self.setpoint_value = math.nan
        self.power = 0.0
        self.energy = 0.0
        self.limited_windows = 0
        self.rate_max = 0.0
        self.warned = False
        self.last_theta = None

    def check(self, scene) -> None:
        lines = {cmd.text.split()[1]: cls for cls, cmd in scene.declared if len(cmd.text.split()) > 1}
        if self.electric not in lines or lines[self.electric].style != "electric":
            raise self.error(f"electric {self.electric} is not a sinter/electric fix of this script")
        electric = next((fx for fx in scene.fixes if fx.id == self.electric), None)
        if electric is not None:
            self._check_electric(electric)
        if self.sensor and self.sensor[0] == "tooling" and self.tooling is None:
            raise self.error("sensor tooling NAME needs 'tooling TOOL' (the sinter/tooling fix)")
        if self.sensor and self.sensor[0] == "wall":
            wall = self.sensor[1]
            if wall not in scene.wall_fixes or "contacts" not in scene.wall_fixes[wall][2]:
                raise self.error(f"sensor wall {wall} is not a wall fix with 'contacts' of this script")

    def _check_electric(self, electric) -> None:
        self.electric_model = electric.model   # model zohdi's "current" is J* (A/m^2)
        if electric.model == "zohdi" and (self.mode == "voltage" or math.isfinite(self.max_voltage)):
            raise self.error("model zohdi prescribes J* at the electrodes: use 'current' (A/m^2), no voltage")
        if electric.model == "zohdi" and self.tooling is not None:
            raise self.error("tooling needs physical currents: sinter/electric model kirchhoff")

    # ---- reading LAMMPS ---------------------------------------------------------------------
    def _value(self, eng, name: str, what: str) -> float:
        value = eng.variable(name)
        if not isinstance(value, float) or not math.isfinite(value):
            raise self.error(f"{what} v_{name}: needs an equal-style variable with a finite value, got {value!r}")
        return value

    def read_sensor(self, ctx) -> float:
        """The sensor's temperature (K): the mean over its group, or over the particles touching its
        wall (NaN when none does). Collective.

        Parameters
        ----------
        ctx : coupler.api.Context

        Returns
        -------
        float
        """
        eng = ctx.engine
        if self.sensor[0] == "tooling":
            return self.tooling_fix_element.temperature
        theta = np.asarray(eng.field("temperature"))
        if self.sensor[0] == "group":
            inside = in_group(self.members, eng.tags())
            total, count = global_sum(eng.comm, float(theta[inside].sum())), global_sum(eng.comm, float(inside.sum()))
        else:
            g = ctx.graph if ctx.graph is not None else ctx.last_graph
            touching = g.walls[self.sensor[1]].index
            values = g.collect(eng.field("temperature"))[touching]
            total, count = float(values.sum()), float(len(values))
        return total / count if count else math.nan

    # ---- stages ---------------------------------------------------------------------------
    def _attach(self, ctx) -> None:
        """The electric fix, the sensor's group and the variables, checked (collective)."""
        eng = ctx.engine
        self.electric_fix = ctx.fix(self.electric)
        self._check_electric(self.electric_fix)
        if self.sensor and self.sensor[0] == "group":
            if not eng.has_group(self.sensor[1]):
                raise self.error(f"sensor group {self.sensor[1]} does not exist")
            self.members = group_members_by_tag(eng, self.sensor[1])
        self.tooling_fix = ctx.fix(self.tooling) if self.tooling else None
        if self.tooling and (self.tooling_fix is None or self.tooling_fix.style != "tooling"):
            raise self.error(f"tooling {self.tooling} is not a sinter/tooling fix of this script")
        if self.sensor and self.sensor[0] == "tooling":
            found = [e for e in self.tooling_fix.elements if e.name == self.sensor[1]]
            if not found:
                raise self.error(f"sensor tooling {self.sensor[1]} is not an element of fix {self.tooling}")
            self.tooling_fix_element = found[0]
        for name, what in ((self.programme, self.mode), (self.setpoint, "setpoint"), (self.polarity, "polarity")):
            if name is not None:
                self._value(eng, name, what)

    def setup(self, ctx) -> None:
        self._attach(ctx)
        self._drive(ctx, 0.0)
        self.power = self._power(ctx)

    def begin_run(self, ctx) -> None:
        """A run resumed from a checkpoint did not call setup(): attach now and give the electric
        fix the saved command (its fields are in the restart file already)."""
        if getattr(self, "electric_fix", None) is None:
            self._attach(ctx)
            if self.tooling_fix is None:
                self._set(self.electric_fix, self.command)
            else:   # the circuit of the saved command at the restored resistances and temperatures
                ef = self.electric_fix
                r_powder = self.saved_r_powder
                r_total = solve_circuit(self.tooling_fix.elements, 1.0, r_powder).r_total
                total = self.command if self.mode == "current" else (
                    self.command / r_total if math.isfinite(r_total) else 0.0)
                self.tooling_fix.circuit = solve_circuit(self.tooling_fix.elements, total, r_powder)
                ef.params.total_current, ef.params.voltage = abs(self.tooling_fix.circuit.current_powder), None

    def accept(self, ctx) -> None:
        self._watch_heating(ctx)
        self._drive(ctx, ctx.dt)
        power = self._power(ctx)
        self.energy += ctx.dt * (ctx.phi * power + (1.0 - ctx.phi) * self.power)
        self.power = power
        self.limited_windows += self.limit != NO_LIMIT

    def _drive(self, ctx, h: float) -> None:
        """The command of the next window (programme or PID, polarity, pulse, compliance), given to
        the electric fix, which re-solves when it changed."""
        eng = ctx.engine
        ef = self.electric_fix
        if self.pid_law is not None:
            self.sensor_value = self.read_sensor(ctx)
            self.setpoint_value = self._value(eng, self.setpoint, "setpoint")
            if math.isfinite(self.sensor_value):
                wanted = self.pid_law.update(h, self.setpoint_value, self.sensor_value)
            else:   # the sensor sees nothing (no particle at its wall): keep the output
                wanted = self.pid_law.state.output
        else:
            wanted = self._value(eng, self.programme, self.mode)
            if self.sensor is not None:
                self.sensor_value = self.read_sensor(ctx)
        if self.polarity is not None:
            wanted = math.copysign(wanted, self._value(eng, self.polarity, "polarity"))
        self.on = self.pulse_train.is_on(eng.time) if self.pulse_train else True
        if not self.on:
            wanted = 0.0
        resistance = getattr(ef, "resistance", math.inf) if ef.model == "kirchhoff" else 0.0
        if self.tooling_fix is not None:
            self._drive_circuit(ctx, ef, wanted, resistance)
            return
        command, self.limit = comply(self.mode, wanted, resistance, self.max_current, self.max_voltage)
        self._pid_at_limit()
        if command != self.command or self.solves_needed(ef, command):
            self._set(ef, command)
            ef.solve(ctx)
        self.command = command

    def _pid_at_limit(self) -> None:
        """A PID whose output sits at its range (the supply's limit in its own unit) is limited by
        it, though comply() found nothing to cut."""
        if self.limit == NO_LIMIT and self.pid_law is not None and self.on and \
                self.pid_law.state.output >= self.pid_law.output_max:
            self.limit = CURRENT_LIMIT if self.mode == "current" else VOLTAGE_LIMIT

    def _drive_circuit(self, ctx, ef, wanted: float, r_powder: float) -> None:
        """The supply on the tooling's circuit: compliance on R_total, the powder's share of the
        current to the electric fix (galvanostatic), re-solved when it changed."""
        tool = self.tooling_fix
        r_total = solve_circuit(tool.elements, 1.0, r_powder).r_total
        command, self.limit = comply(self.mode, wanted, r_total, self.max_current, self.max_voltage)
        self._pid_at_limit()
        total = command if self.mode == "current" else (command / r_total if math.isfinite(r_total) else 0.0)
        tool.circuit = solve_circuit(tool.elements, total, r_powder)
        powder = abs(tool.circuit.current_powder)
        if ef.params.total_current != powder or ef.params.voltage is not None:
            ef.params.total_current, ef.params.voltage = powder, None
            ef.solve(ctx)
        self.command = command

    def solves_needed(self, ef, command: float) -> bool:
        """Whether the electric fix's current command differs from ``command`` (its line's value
        before the first window).

        Parameters
        ----------
        ef : ElectricFix
        command : float

        Returns
        -------
        bool
        """
        if ef.model == "zohdi":
            return any(j != abs(command) for _, j in ef.params.electrodes)
        now = ef.params.total_current if self.mode == "current" else ef.params.voltage
        return now is None or now != abs(command)

    def _set(self, ef, command: float) -> None:
        p = ef.params
        if ef.model == "zohdi":
            p.electrodes = [(wall, abs(command)) for wall, _ in p.electrodes]
        elif self.mode == "current":
            p.total_current, p.voltage = abs(command), None
        else:
            p.total_current, p.voltage = None, abs(command)

    def _power(self, ctx) -> float:
        """Electrical power (W) of the accepted state: the Joule heat of the electric fix's field
        over its absorption (the heat the particles get is a of it). Collective."""
        ef = self.electric_fix
        eng = ctx.engine
        tooling = sum(self.tooling_fix.circuit.joule.values()) if self.tooling_fix is not None else 0.0
        if not ef.heats:
            return electrical_state(self.mode, self.command, self._resistance())[2]
        return global_sum(eng.comm, float(np.sum(eng.field("joule")))) / ef.absorption + tooling

    def _resistance(self) -> float:
        """The load the supply sees (ohm): the whole circuit with tooling, else the powder."""
        if self.tooling_fix is not None and self.tooling_fix.circuit is not None:
            return self.tooling_fix.circuit.r_total
        ef = self.electric_fix
        return getattr(ef, "resistance", math.inf) if ef.model == "kirchhoff" else math.nan

    def _watch_heating(self, ctx) -> None:
        """The fastest particle heating of the window just finished (K/s); one warning past
        warn_rate."""
        eng = ctx.engine
        g = ctx.graph if ctx.graph is not None else ctx.last_graph
        if "temperature" not in eng.fields or g is None:
            return
        order = np.argsort(g.tag)
        now = (g.tag[order], np.array(g.collect(eng.field("temperature")))[order])
        if self.last_theta is not None and np.array_equal(self.last_theta[0], now[0]) and ctx.dt > 0:
            rate = float(np.max(np.abs(now[1] - self.last_theta[1]))) / ctx.dt if len(now[1]) else 0.0
            self.rate_max = max(self.rate_max, rate)
            if rate > self.warn_rate and not self.warned:
                i, v, p = electrical_state(self.mode, self.command, self._resistance())
                ctx.warn(f"fix {self.id} sinter/supply: a particle heated at {rate:.3g} K/s (> warn_rate "
                         f"{self.warn_rate:g} K/s) in the window to t = {eng.time:.6g} s, the supply at "
                         f"{i:.4g} A, {v:.4g} V, {p:.4g} W: limit the supply (max_current, max_voltage), "
                         "control it (current pid), or look for a hot spot (a contact, the tooling)")
                self.warned = True
        self.last_theta = now

    def max_window(self, ctx) -> float:
        return self.pulse_train.to_next_edge(ctx.engine.time) if self.pulse_train else math.inf

    # ---- output and restart ----------------------------------------------------------------
    def column_units(self) -> dict[str, str]:
        units = super().column_units()
        if getattr(self, "electric_model", None) == "zohdi":
            units["supply_current"] = "A/m^2"
        return units

    def values(self, ctx) -> dict:
        ef = self.electric_fix
        current, voltage, power = electrical_state(self.mode, self.command, self._resistance())
        if ef.model == "zohdi":
            current, voltage, power = self.command, math.nan, self.power
        return {"supply_current": current, "supply_voltage": voltage, "supply_power": power,
                "supply_limit": self.limit, "supply_on": int(self.on), "supply_sensor": self.sensor_value,
                "supply_setpoint": self.setpoint_value}

    def global_values(self, ctx) -> dict:
        row = self.values(ctx)
        return {"current": row["supply_current"], "voltage": row["supply_voltage"], "power": row["supply_power"],
                "sensor": row["supply_sensor"], "setpoint": row["supply_setpoint"], "limit": float(row["supply_limit"])}

    def summary(self) -> dict:
        return {"supply_energy": self.energy, "supply_limited_windows": self.limited_windows,
                "supply_heating_rate_max": self.rate_max}

    def state(self) -> dict:
        return {"command": self.command, "limit": self.limit, "on": self.on, "power": self.power,
                "energy": self.energy, "limited_windows": self.limited_windows, "rate_max": self.rate_max,
                "warned": self.warned, "pid": dict(vars(self.pid_law.state)) if self.pid_law else None,
                "sensor": self.sensor_value, "setpoint": self.setpoint_value,
                "r_powder": self.tooling_fix.circuit.r_powder if self.tooling_fix and self.tooling_fix.circuit else None}

    def load_state(self, state: dict) -> None:
        self.command, self.limit, self.on = float(state["command"]), int(state["limit"]), bool(state["on"])
        self.power, self.energy = float(state["power"]), float(state["energy"])
        self.limited_windows, self.rate_max = int(state["limited_windows"]), float(state["rate_max"])
        self.warned = bool(state["warned"])
        self.sensor_value, self.setpoint_value = float(state["sensor"]), float(state["setpoint"])
        self.tooling_fix = None   # attached again at the first run (begin_run)
        self.saved_r_powder = math.inf if state.get("r_powder") is None else float(state["r_powder"])
        if self.pid_law is not None and state["pid"] is not None:
            self.pid_law.state = PIDState(**state["pid"])
