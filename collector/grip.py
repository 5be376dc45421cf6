"""The two parts every grasp in forcepool is made of: watching the grip, and holding a grasp force.

:class:`GripWatch` tells, sample by sample, when the grasp force has stayed over the force limit, when the grip has
been lost (the object dropped), and when a new slip event starts. :class:`ForceHold` is the force-holding controller
that moves the commanded gap until the measured grasp force sits at a target, and says when it has settled there.

The trial (forcepool.collector.trial_machine), the fixed-force lift of the grasp check and of label verification
(forcepool.collector.fixed_force_lift) and teleoperation (forcepool.collector.teleop) are all built from these two,
so a slip, a drop or the force limit means the same thing in each. Both are pure: observations in, decisions out.
"""

from __future__ import annotations

import math
from collections import deque

from forcepool.collector.machine_io import Observation
from forcepool.collector.params import ForceHoldSettings, ProtocolParams


class GripWatch:
    """Watches one grasp for the force limit, a lost grip and slip events (the protocol's thresholds).

    - over the limit: the grasp force above ``force_limit_n`` for ``force_confirm_s`` (contact forces ring for a few
      milliseconds when a heavy object stops slipping; one sample is not the limit);
    - dropped: the grasp force below ``drop_force_fraction`` of a reference force (the start or target force) for
      ``drop_confirm_s``;
    - a slip event: the tactile slip flag, at least ``slip_refractory_s`` after the previous event (a slip within
      that window is the same slip).
    """

    def __init__(self, params: ProtocolParams) -> None:
        self.params = params
        self.slip_events = 0
        self.last_slip_event_s = -math.inf
        # When the grasp force went over the limit, and under the drop threshold, in the spell that lasts now (None:
        # not now). Every sample is seen, so a sample back on the right side starts the confirmation again.
        self._over_since_s: float | None = None
        self._low_since_s: float | None = None

    def over_limit(self, obs: Observation) -> bool:
        """Whether the grasp force has now been over the force limit for force_confirm_s."""
        p = self.params
        if not obs.grasp_force_n > p.force_limit_n:
            self._over_since_s = None
            return False
        if self._over_since_s is None:
            self._over_since_s = obs.t_s
        return obs.t_s - self._over_since_s >= p.force_confirm_s

    def dropped(self, obs: Observation, reference_force_n: float) -> bool:
        """Whether the grasp force has now been below drop_force_fraction x reference_force_n for drop_confirm_s."""
        p = self.params
        if not obs.grasp_force_n < p.drop_force_fraction * reference_force_n:
            self._low_since_s = None
            return False
        if self._low_since_s is None:
            self._low_since_s = obs.t_s
        return obs.t_s - self._low_since_s >= p.drop_confirm_s

    def new_slip(self, obs: Observation) -> bool:
        """Whether a new slip event starts with this sample (counted in slip_events)."""
        if obs.slip and obs.t_s - self.last_slip_event_s >= self.params.slip_refractory_s:
            self.slip_events += 1
            self.last_slip_event_s = obs.t_s
            return True
        return False

    def new_lift(self) -> None:
        """A new lift starts: forget a low force seen so far, and the last slip event's time."""
        self._low_since_s = None
        self.last_slip_event_s = -math.inf

    def reset_limit(self) -> None:
        """Forget a high force seen so far (after loosening from it)."""
        self._over_since_s = None


class ForceHold:
    """The force-holding controller: moves the commanded gap so that the measured grasp force sits at a target.

    The gap command integrates the force error, so the force settles at the target with no steady error whatever
    the object's stiffness; above the force limit it opens at the search speed, whatever the target.
    """

    def __init__(self, settings: ForceHoldSettings, force_limit_n: float, open_gap_mm: float,
                 min_gap_mm: float) -> None:
        self.settings = settings
        self.force_limit_n = force_limit_n
        self.open_gap_mm = open_gap_mm
        self.min_gap_mm = min_gap_mm
        self._target_force_n: float | None = None
        # The last settle_s of samples, as times and grasp forces, and how many of those forces are off the target
        # by more than the sample tolerance: settled is asked every step, so it must not rescan the window.
        self._times_s: deque[float] = deque()
        self._forces_n: deque[float] = deque()
        self._off_target = 0
        self._t_target_s = 0.0

    @property
    def target_force_n(self) -> float | None:
        """The grasp force held now (N), or None; set with :meth:`set_target`."""
        return self._target_force_n

    def set_target(self, target_force_n: float | None, t_s: float) -> None:
        """Hold this grasp force from now on (None: hold nothing); the settling starts again."""
        self._target_force_n = target_force_n
        self._times_s.clear()
        self._forces_n.clear()
        self._off_target = 0
        self._t_target_s = t_s

    def restart_settling(self, t_s: float) -> None:
        """Forget the samples seen so far: the force must settle again from t_s."""
        self.set_target(self._target_force_n, t_s)

    def next_gap_mm(self, obs: Observation, dt_s: float, gap_command_mm: float) -> float:
        """The gap to command now, given the one commanded last (unchanged while no target is set)."""
        target_n = self._target_force_n
        if target_n is None:
            return gap_command_mm
        s = self.settings
        force_n = obs.grasp_force_n
        if force_n < s.contact_force_n:
            speed_mm_s = s.search_speed_mm_s
        else:
            speed_mm_s = max(-s.max_speed_mm_s, min(s.max_speed_mm_s, s.gain_mm_per_n_s * (target_n - force_n)))
        if force_n > self.force_limit_n:
            speed_mm_s = min(speed_mm_s, -s.search_speed_mm_s)
        self._track(obs.t_s, force_n, target_n)
        return min(self.open_gap_mm, max(self.min_gap_mm, gap_command_mm - speed_mm_s * dt_s))

    def _track(self, t_s: float, force_n: float, target_n: float) -> None:
        times_s, forces_n = self._times_s, self._forces_n
        tolerance_n = self.settings.sample_tolerance_n
        times_s.append(t_s)
        forces_n.append(force_n)
        if abs(force_n - target_n) > tolerance_n:
            self._off_target += 1
        start_s = t_s - self.settings.settle_s - 1e-9
        while times_s and times_s[0] < start_s:
            times_s.popleft()
            if abs(forces_n.popleft() - target_n) > tolerance_n:
                self._off_target -= 1

    @property
    def settled(self) -> bool:
        """Whether the grasp force has settled at the target (see ForceHoldSettings)."""
        target_n = self._target_force_n
        times_s = self._times_s
        if target_n is None or not times_s or self._off_target:
            return False
        s = self.settings
        if times_s[-1] - max(times_s[0], self._t_target_s) < s.settle_s - 1e-9:
            return False
        return abs(self.settled_force_n - target_n) <= s.mean_tolerance_n

    @property
    def settled_force_n(self) -> float:
        """The mean grasp force over the last settle_s (0 before any sample)."""
        forces_n = self._forces_n
        return sum(forces_n) / len(forces_n) if forces_n else 0.0

    def waited_s(self, t_s: float) -> float:
        """How long since the target was set (or settling restarted)."""
        return t_s - self._t_target_s
