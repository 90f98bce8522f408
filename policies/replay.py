"""Replaying a learned skill graph: open loop, with goal detection and retry (the papers'
strategy, METHODS §4), and with a recovery policy that takes over where the oracle sees a
failure (manigraph's step).

The oracle is the goal detector: a skill ends when the oracle sees the success mode of that
skill, or of one further along the graph. Without goal detection (open loop) each skill runs
its learned duration. Either way the oracle watches every frame, so its verdicts can be compared
with the simulator's ground truth afterwards; where a task is judged by exploration
(``task_judge``), the verdicts are those of the explorations after each skill instead.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from manigraph._core import WORLD_CONTACT_FEATURES, ManipulationGraph, Oracle, window_features
from manigraph.envs.control import Motion
from manigraph.envs.driver import FRAMES_PER_STEP, Driver
from manigraph.envs.episodes import Episode, oracle_frame
from manigraph.envs.exploration import confirm_by_probe, explore, explores_rotations
from manigraph.envs.haptics import frame_arrays
from manigraph.envs.registration import RETRY_ATTEMPTS
from manigraph.envs.retry import RetryDriver
from manigraph.goals import GoalDetector, GoalStream
from manigraph.skills import PlannedSkill

#: The goal is checked over the last part of a skill's motion: its success mode must be
#: entered after this share of the motion. (Ending skills early on the first success verdict,
#: as the papers' goal detectors do, cut the peg's slide short: the window verdicts during a
#: motion are not reliable enough yet, see the notes of issue 5.)
GOAL_WINDOW_SHARE = 0.7
GOAL_HOLD = 0.3  # s
RETRY_FORCE = 1.0  # N per retry (METHODS §4)


class Watch:
    """One oracle environment fed a replay's frames; remembers what the oracle said."""

    def __init__(
        self, graph: ManipulationGraph, config: dict | None = None, online: bool = True
    ) -> None:
        cfg = {"advance": False, "termination": "goal"}
        cfg.update(config or {})
        self.oracle = Oracle(graph, 1, cfg)
        self.oracle_graph = graph
        self.n_skills = graph.skill_graph.num_skills
        self.reached = False  # the current skill's success has been seen
        self.mode = -1  # the mode the oracle's window is in (-1: none yet, or novel)
        self.goal_skill = graph.goal_skill
        # The oracle's verdict on the task: the goal skill's success mode was the last mode
        # entered (a failure entered afterwards takes it back).
        self.goal_held = False
        # Whether the window verdicts decide goals and the task's verdict (off where the
        # explorations after each skill judge them, GraphReplay's judge="exploration": then
        # only a recovery policy's steps are fed, and they only set ``mode``).
        self.online = online

    def set_skill(self, skill: int) -> None:
        self.oracle.set_skill(0, skill)
        self.reached = False

    @property
    def skill(self) -> int:
        return self.oracle.skill(0)

    def in_success(self) -> bool:
        """Whether the oracle's window is in the current skill's success mode now."""
        return self.mode >= 0 and self.mode == self.oracle_graph.success_mode(self.skill)

    def feed(self, frames: np.ndarray) -> dict:
        out = self.oracle.step(frames.reshape(1, -1, frames.shape[-1]))
        j = {k: v[0] for k, v in out.items()}
        self.mode = int(j["mode"])
        if not self.online:
            return j
        self.reached |= bool(j["success"])
        if j["success"]:
            self.goal_held = self.skill == self.goal_skill
        elif j["failure"]:
            self.goal_held = False
        return j


def _mode_features(frames: np.ndarray) -> np.ndarray:
    """Mode features of recorded oracle frames as mode discovery reads an exploration: the
    mean of its half-overlapping windows (of one window's frames, that window's features)."""
    from manigraph.pipeline.learn import MODE_STRIDE, MODE_WINDOW

    return window_features(frames, MODE_WINDOW, MODE_STRIDE).mean(axis=0)


#: How goal detection judges a skill's outcome (see GraphReplay).
JUDGES = ("online", "exploration")
#: The detector that judges a recovery's probe in a replay, whatever the judge: the window
#: detector, as the recovery environments' reward does. Until session 33 a replay judged by
#: exploration judged the probe so too: after the unscrew's turn (then where the probe ended)
#: the twisting torque is 5-8 sd low for a landing 1.6-2 mm too far along the slot, which the
#: window detector's wider spread hid. The probe now runs the rest of the plan, whose twists
#: walk such blades out of the slot; judged either way it confirmed no bad landing of
#: ``benches/unscrew_probe_agreement.py`` (seed 0's graph: 23 of 24 agree either way), and
#: judged by exploration it refused a good landing of the bundled graph four times over.
PROBE_DETECTOR = "window"


def task_judge(config) -> str:
    """The judge a task's replays use: ``"exploration"`` for unscrewing, ``"online"`` else.

    The twisting skills end while the screw turns, and mode discovery's explorations after each
    skill leave the blade preloaded against the slot (0.6 N lateral at rest): the windows of a
    replay without them match no mode, and the oracle missed 26 of 60 nominal successes. The
    peg's and the grasp's skills end at rest, where the online windows show the state (peg:
    oracle agreement 100% of 60 and of 120).
    """
    return "exploration" if config.task == "unscrew" else "online"


def exploration_features(
    graph: ManipulationGraph,
    skill: int,
    x: np.ndarray,
    after_recovery: bool,
    world: Sequence[int] = WORLD_CONTACT_FEATURES,
) -> Sequence[int] | None:
    """The features an exploration after ``skill`` is judged on (None: all of them).

    After a confirmed recovery, the held object's contact with the world (``world``). So
    too where the exploration matches no mode on all its features: the electrodes read how
    the tool sits in the hand, which six demonstrated executions do not span. Unscrewing with
    seed 1: after the twists, 3 of 10 held-out nominal executions read novel by the electrodes
    alone (finger means 4-5 sd from the twist's success, the world contact within 0.5 sd), and
    the oracle missed their success. A known mode on all features, a failure say, stands.
    """
    return judge_exploration(graph, skill, x, after_recovery, world)[0]


def judge_exploration(
    graph: ManipulationGraph,
    skill: int,
    x: np.ndarray,
    after_recovery: bool,
    world: Sequence[int] = WORLD_CONTACT_FEATURES,
):
    """The features ``exploration_features`` picks and the graph's verdict on them
    (``ManipulationGraph.judge``'s triple): one judge call where all the features decide."""
    if not after_recovery:
        judged = graph.judge(skill, x, None, "exploration")
        if not judged[2].novel:
            return None, judged
    return world, graph.judge(skill, x, world, "exploration")


#: A recovery policy: observation -> action.
Policy = Callable[[np.ndarray], np.ndarray]


#: The recovery oracle's settings: as in the recovery environments (``skip_ahead``, which the
#: task decides, and the probe's detector are added by :func:`recover`).
RECOVERY_ORACLE = {
    "termination": "skill_success",
    "advance": False,
    "verify": True,
}


def recovery_driver(
    episode: Episode,
    run: SkillRun,
    plan: list[PlannedSkill] | None,
    kind: str | None = None,
) -> Driver:
    """The driver a recovery of ``run`` (the skill whose goal was not detected) acts through:
    corrective retries of that skill for ``kind="retry"`` (see :mod:`manigraph.envs.retry`),
    2 mm steps for any other kind (an environment's ``"recovery"`` or ``"task"``); by default
    as the task's ``recovery_kind`` says."""
    if (kind or episode.task.recovery_kind) != "retry":
        return Driver(episode)
    skill = next((p for p in plan or [] if p.skill == run.skill), None)
    if skill is None or run.start_pose is None or run.target is None:
        raise ValueError(
            f"a corrective retry of skill {run.skill} needs the plan's skill and where it "
            "started and aimed (a SkillRun from GraphReplay)"
        )
    return RetryDriver(episode, skill, run.start_pose, run.start_grip, run.target)


def recover(
    episode: Episode,
    watch: Watch,
    run: SkillRun,
    policy: Policy,
    max_steps: int,
    plan: list[PlannedSkill] | None = None,
    probe_detector: str = "window",
) -> tuple[bool, int]:
    """Lets ``policy`` act, as in a recovery environment, until the oracle sees the success of
    ``run``'s skill or of a later skill, confirmed by a probe (with ``plan``: the next planned
    skill, then explorations); returns whether it did and the skill reached. Where the task
    recovers by corrective retries, at most ``RETRY_ATTEMPTS`` of them (one per action).
    ``probe_detector``: the graph's detector that judges the probe (the oracle's setting;
    the recovery environments use ``"window"``)."""
    skill = run.skill
    config = {
        **RECOVERY_ORACLE,
        "skip_ahead": episode.task.recovery_skips_ahead,
        "probe_detector": probe_detector,
    }
    rec = Oracle(watch.oracle_graph, 1, config)
    rec.reset(0, skill)
    driver = recovery_driver(episode, run, plan)
    if isinstance(driver, RetryDriver):
        max_steps = min(max_steps, RETRY_ATTEMPTS)
    n_modes, n_skills = rec.num_modes, watch.n_skills
    onehot = np.eye(n_skills)[skill]
    if episode.frames == 0:
        frames = oracle_frame(episode.sim.read())[None]
    else:
        frames = episode.oracle_frames(max(0, episode.frames - FRAMES_PER_STEP))
    obs = driver.observation(frames, np.full(n_modes, 1.0 / n_modes), onehot)
    for _ in range(max_steps):
        frames = driver.act(policy(obs))
        watch.feed(frames)
        j = rec.step(frames[None])
        if j["verify"][0]:
            start = episode.frames
            confirm_by_probe(rec, 0, episode, j, driver.skill_posture(), plan, watch.oracle_graph)
            frames = episode.oracle_frames(start)
            watch.feed(frames)
        frames = frames[-FRAMES_PER_STEP:]
        if j["terminated"][0]:
            return True, int(j["skill"][0])
        obs = driver.observation(frames, j["belief"][0], np.eye(n_skills)[int(j["skill"][0])])
    return False, skill


@dataclass
class SkillRun:
    skill: int
    start_frame: int
    end_frame: int
    goal_detected: bool  # the oracle saw its success (acted on only with goal detection)
    attempts: int
    recovered: bool = False
    # Its goal was not detected at the first attempt and the recovery policy did not act: it
    # never trained at this skill's failures (GraphReplay's recovery_skills).
    untrained: bool = False
    # The oracle's last verdict on the skill matched no mode (after a recovery, no failure to
    # recover from).
    novel: bool = False
    # Where the skill started (controller pose and finger targets) and the pose it aimed at: a
    # corrective retry runs it again from there, displaced.
    start_pose: np.ndarray | None = None
    start_grip: np.ndarray | None = None
    target: np.ndarray | None = None


@dataclass
class ReplayResult:
    success: bool  # ground truth
    oracle_goal: bool  # the oracle's verdict: the goal skill's success mode held at the end
    runs: list[SkillRun] = field(default_factory=list)
    first_failure: int | None = None  # plan index where the first goal was not detected

    @property
    def failure_detected(self) -> bool:
        return self.first_failure is not None


class GraphReplay:
    """Runs a plan in an episode.

    ``goal_detection``: check each skill's goal, the oracle's success verdict over the last 30%
    of its motion, and retry with +1 N up to ``max_retries`` times when it does not come; off,
    skills run open loop. ``goal_detectors`` (skill -> :class:`manigraph.goals.GoalDetector`)
    checks those skills' goals by their tactile goal detectors instead, as 001 does: the skill
    ends as soon as its detector fires in that part of the motion. ``recovery``: a
    policy that takes over, for at most ``recovery_steps`` steps, where a goal was not detected
    (after a confirmed recovery only where the oracle's verdict is one of the graph's modes: a
    state none explains, the object held anew, is no failure the policy learned from).
    ``recovery_skills``: the skills whose failures the policy recovers (None: every skill;
    a trained policy's are those it trained on, ``training.trained_skills``); where a goal of
    another skill is not detected, the ``max_retries`` +1 N retries run as without a policy,
    and the replay goes on (``SkillRun.untrained`` tells). Where the policy acts, it takes
    over at once, without them.
    ``stop_at_failure`` ends the replay at the first undetected goal (a recovery environment
    starts there). ``after_skill`` runs after each skill (the explorations of mode discovery).

    ``judge``: how goal detection sees a skill's outcome. ``"online"``: the oracle's verdicts
    on the windows of the motion's last part. ``"exploration"``: as 000 executes a
    manipulation graph, the exploratory movements of mode discovery after the skill, their
    mean window classified by the graph's exploration detector (:func:`task_judge` says
    which tasks need it); open loop then explores after every skill too, without acting on
    what it sees.
    """

    def __init__(
        self,
        plan: list[PlannedSkill],
        graph: ManipulationGraph | None = None,
        *,
        goal_detection: bool = True,
        max_retries: int = 0,
        recovery: Policy | None = None,
        recovery_steps: int = 80,
        stop_at_failure: bool = False,
        after_skill: Callable[[Episode, int, PlannedSkill], None] | None = None,
        oracle_config: dict | None = None,
        goal_detectors: Mapping[int, GoalDetector] | None = None,
        judge: str = "online",
        recovery_skills: frozenset[int] | None = None,
    ) -> None:
        if graph is None and (goal_detection or recovery is not None):
            raise ValueError("goal detection and recovery need a manipulation graph")
        if judge not in JUDGES:
            raise ValueError(f"judge = {judge!r}: must be one of {list(JUDGES)}")
        if judge == "exploration" and goal_detectors:
            raise ValueError("judge='exploration' and tactile goal detectors exclude each other")
        self.judge = judge
        self.plan, self.graph = plan, graph
        self.goal_detection, self.max_retries = goal_detection, max_retries
        self.recovery, self.recovery_steps = recovery, recovery_steps
        self.recovery_skills = recovery_skills
        self.stop_at_failure, self.after_skill = stop_at_failure, after_skill
        self.oracle_config = oracle_config
        self.goal_detectors = dict(goal_detectors or {})

    def run(self, episode: Episode) -> tuple[ReplayResult, Watch | None]:
        watch = (
            Watch(self.graph, self.oracle_config, online=self.judge == "online")
            if self.graph is not None
            else None
        )
        result = ReplayResult(False, False)
        plan_index = {p.skill: i for i, p in enumerate(self.plan)}
        i = 0
        while i < len(self.plan):
            ps = self.plan[i]
            ctl = episode.controller
            target = ps.target if i == 0 else ctl.pose + (ps.target - self.plan[i - 1].target)
            if watch is not None:
                watch.set_skill(ps.skill)
            start_frame, attempts, reached = episode.frames, 0, False
            start_pose, start_grip = ctl.pose.copy(), ctl.fingers.copy()
            force = np.zeros(3)
            recovered_before = any(r.recovered for r in result.runs)
            policy_acts = self.recovery is not None and (
                self.recovery_skills is None or ps.skill in self.recovery_skills
            )
            # A recovery policy takes over at once where it acts; elsewhere the papers' +1 N.
            retries = 0 if policy_acts else self.max_retries
            while True:
                attempts += 1
                reached, novel = self._run_motion(
                    episode, watch, ps, target, force, after_recovery=recovered_before
                )
                if reached or not self.goal_detection or attempts > retries:
                    break
                force = force + np.array([0.0, 0.0, -RETRY_FORCE])
            run = SkillRun(
                ps.skill,
                start_frame,
                episode.frames,
                reached,
                attempts,
                novel=novel,
                start_pose=start_pose,
                start_grip=start_grip,
                target=target,
                untrained=self.recovery is not None
                and not policy_acts
                and (attempts > 1 or not reached),
            )
            if self.goal_detection and not reached:
                if result.first_failure is None:
                    result.first_failure = i
                if self.stop_at_failure:
                    result.runs.append(run)
                    break
                # After a confirmed recovery a state no mode explains is no failure to recover
                # from: the recovery left the object held anew, which the graph's later modes
                # never saw (after a recovered landing the twists read novel while the screw
                # turned, and a corrective retry of a twist lifted the blade out of the slot).
                # Before one, it is where the replay went wrong, as where training starts.
                if policy_acts and not (novel and recovered_before):
                    run.recovered, reached = recover(
                        episode,
                        watch,
                        run,
                        self.recovery,
                        self.recovery_steps,
                        self.plan,
                        PROBE_DETECTOR,
                    )
                    run.end_frame = episode.frames
                    if run.recovered:
                        watch.set_skill(reached)
                        watch.goal_held = reached == watch.goal_skill
            result.runs.append(run)
            if self.after_skill is not None:
                self.after_skill(episode, i, ps)
            # With skip_ahead the oracle may have recognised a skill further on: go on after it.
            # After a recovery, go on after the skill its probe ran (whatever the judge).
            online = watch is not None and self.goal_detection and self.judge == "online"
            at = watch.skill if online or run.recovered else ps.skill
            i = max(i, plan_index.get(at, i)) + 1
        if watch is not None:
            # The task's verdict: the goal skill's success held at the end, and every skill on
            # the way seen to succeed (or recovered). Grasp ends as it began, the cylinder on
            # the table and the hand empty: only the lift's verdict tells a slip. A skill seen
            # to succeed (or recovered) where its success modes are none a skill before it
            # ends in shows a state only the skills before it lead to: their verdicts are
            # superseded. Four pinch retries that missed, then a lift retry that brought the
            # cylinder up, confirmed, was a task judged failed that succeeded; so was a pinch
            # by the cylinder's edge, which mode discovery had seen miss, whose lift was seen
            # to hold the cylinder up (grasp seed 0: 3 of 4 false negatives). The release's
            # empty hand on the table is the reach's too: it supersedes nothing.
            proofs = [
                k
                for k, r in enumerate(result.runs)
                if (r.recovered or r.goal_detected) and self._new(r)
            ]
            since = proofs[-1] if proofs else 0
            result.oracle_goal = watch.goal_held and all(
                r.goal_detected or r.recovered for r in result.runs[since:]
            )
        result.success = bool(episode.recording().success)
        return result, watch

    def _new(self, run: SkillRun) -> bool:
        """Whether ``run``'s skill, seen in its success mode, shows a state only the skills
        before it in the plan lead to: no skill before it ends in that mode, succeeding or
        failing (the release's, the empty hand on the table, is the reach's too), and the
        skill cannot fail into a state a skill before it succeeds in (the place, failing into
        the reach's empty hand on the table, may come round to the cylinder standing in the
        fingers without a lift: a random pinch retry that failed, the lift failed, then the
        place was seen to succeed, and the task failed). Until session 42 all the success
        modes a skill's explorations reached counted, its failures too: on mujoco 4.2.0's
        grasp graph the lift, failing into the empty hand above the table that a reach fails
        in too, proved nothing even seen holding the cylinder up."""
        before = {p.skill for p in self.plan[: [p.skill for p in self.plan].index(run.skill)]}
        mode = self.graph.success_mode(run.skill)
        earlier_successes = {self.graph.success_mode(s) for s in before}
        return (
            mode is not None
            and not before & set(self.graph.modes[mode]["skills"])
            and not earlier_successes & set(self.graph.failure_modes(run.skill))
        )

    def _explore_and_judge(self, episode, watch, ps, after_recovery) -> tuple[bool, bool]:
        """Explores after the skill and judges the exploration against its modes; returns
        whether it shows the skill's success and whether it matches no mode. After a
        confirmed recovery it is judged on the held object's contact with the world, as the
        recovery's probe is: the policy's grip and pushing left the tool sitting anew in the
        hand, which the electrodes read (the twists that loosened the screw after a retried
        landing read novel by one finger's peak electrode).

        One that matches no mode on all its features is judged on the world contact too
        (``exploration_features``)."""
        first, last = explore(episode, rotations=explores_rotations(episode.config))
        x = _mode_features(episode.oracle_frames(first, last))
        return self._act_on(
            watch, ps, judge_exploration(self.graph, ps.skill, x, after_recovery)[1]
        )

    def _foreign(self, skill: int, mode: int) -> bool:
        """Whether the online verdict ``mode`` (among all modes) is none of ``skill``'s own,
        its success and its failure modes (a skill without any has none foreign)."""
        success = self.graph.success_mode(skill)
        own = ([] if success is None else [success]) + list(self.graph.failure_modes(skill))
        return mode >= 0 and bool(own) and mode not in own

    def _judge(self, watch, ps, x, features, detector) -> tuple[bool, bool]:
        """Judges a skill's end by the mode features ``x`` (on ``features`` only, unless
        None) and the graph's ``detector``, among the skill's own modes (``_act_on``)."""
        return self._act_on(watch, ps, self.graph.judge(ps.skill, x, features, detector))

    def _act_on(self, watch, ps, judged) -> tuple[bool, bool]:
        """Takes the graph's verdict on a skill's end (``ManipulationGraph.judge``'s triple):
        whether it shows the skill's success and whether it matches no mode; the task's
        verdict follows."""
        success, failure, verdict = judged
        if success:
            watch.goal_held = ps.skill == watch.goal_skill
        elif failure or ps.skill == watch.goal_skill:
            watch.goal_held = False
        return bool(success), bool(verdict.novel)

    def _run_motion(
        self, episode, watch, ps, target, force, after_recovery=False
    ) -> tuple[bool, bool]:
        """Runs the skill's motion; returns whether its goal was seen and whether the
        oracle's last verdict on it matched no mode (novel). ``after_recovery``: a recovery
        was confirmed earlier in the episode."""
        # Watched by the oracle, the target is held a moment, so that the oracle's window can
        # fill with the state the skill ended in; open loop too, which only does not act on
        # the verdict (the task's verdict needs every skill's: without the hold the peg's
        # first two skills moved on before their contact reached the window).
        # Judged by exploration, open loop explores after every skill too (it only does not
        # act on the verdicts): the world a skill ends in is then the one mode discovery saw,
        # where explorations after every skill had pushed and turned the tool.
        by_exploration = watch is not None and self.judge == "exploration"
        hold = GOAL_HOLD if watch is not None and not by_exploration else 0.0
        motion = Motion(f"skill_{ps.skill}", target, ps.duration, ps.grip, force, hold=hold)
        if watch is None:
            episode.run(motion)
            return False, False
        if by_exploration:
            # The whole motion, unwatched: no window verdict counts, the exploration judges.
            episode.run(motion)
            return self._explore_and_judge(episode, watch, ps, after_recovery)
        check_from = int(GOAL_WINDOW_SHARE * motion.frames)
        count = [0]
        detector = self.goal_detectors.get(ps.skill) if self.goal_detection else None
        stream = GoalStream(detector) if detector is not None else None

        def goal(frame) -> bool:
            count[0] += 1
            watch.feed(oracle_frame(frame)[None, :])
            if count[0] == check_from:
                # Only a success held now or entered from here on counts: a skill may reach
                # its success mode early in the motion (the peg drops into the groove at the
                # start of the slide) and hold it to the end.
                watch.reached = watch.in_success()
            if stream is not None:  # fills its window from the start, checks from check_from
                arrays = frame_arrays(frame.electrodes, frame.vibration)
                return stream.feed(arrays, check=count[0] >= check_from)
            return False

        fired = episode.run(motion, goal)
        novel = watch.mode < 0  # the window, full after the hold, matched no mode
        if stream is not None:
            return fired, novel
        if after_recovery or novel or self._foreign(ps.skill, watch.mode):
            # The last window judged on the held object's contact with the world, as the
            # probe and the exploration judge are (``exploration_features``): a grasp retried
            # from a displaced start holds the cylinder elsewhere in the hand, and the placed
            # cylinder's window read novel by the electrodes alone (13.8 and 17.7 sd on two
            # fingers; on the world contact within its envelope) after 3 of 10 recoveries
            # that ground truth had succeed. So too a window that matches no mode on all its
            # features, or only another skill's: after a pinch by the cylinder's edge the
            # place read novel (mujoco 4.0.1's graph), or, among all modes, as the pinch's
            # edge hold (4.2.0's), though among the place's own modes it is no known one.
            from manigraph.pipeline.learn import MODE_WINDOW

            x = _mode_features(episode.oracle_frames(episode.frames - MODE_WINDOW))
            return self._judge(watch, ps, x, WORLD_CONTACT_FEATURES, "window")
        return watch.reached, novel  # the oracle's verdict, acted on only with goal detection
