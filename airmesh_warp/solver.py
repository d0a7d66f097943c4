"""The PBD solver: substeps x iterations of drive, predict, kinematics, constraints, velocity update.

One substep, as in Mueller's Ten Minute Physics:

    drive spun bodies                            # drive_spin (scenes with a spin driver)
    x_prev = x;  v += g dt;  x += v dt           # predict_positions
    place scripted particles                     # apply_kinematics
    repeat iterations times:                     # object constraints, then air constraints
        project distances, areas, air elements
    repeat air_passes times:                     # the air constraints alone
        project air elements
    v = (x - x_prev) / dt                        # update_velocities
    friction in pressed air                      # friction.damp_air_contacts (air_friction, collider_friction or object_friction > 0)
"""

from __future__ import annotations

import numpy as np
import warp as wp

from . import block_solver
from .block_solver import BlockSubsteps
from .chebyshev import chebyshev_of
from .colored_copy import ColoredCopy
from .incidence import Incidence
from .kernel_args import (
    StructMemo, drivers_of, friction_of, kinematics_of, launch_of, particles_of, particles_with, rows_at, rows_of, unilateral_of, xpbd_of,
)
from .kernels import air_gather as ag
from .kernels import constraints as ck
from .kernels import friction as fk
from .kernels import integrate as ik
from .kernels import particles as pk
from .launch_ranges import ColorRanges
from .model import ConstraintSet, Control, Model, State, particle_owners
from .motion import BatchedMotion, batched_transform_rows, transform_rows
from .particle_sweep import ParticleSweep
from .params import SolverSettings
from .transfer import upload, upload_rows

# friction acts in air elements pressed below this multiple of their minimum area / volume
AIR_CONTACT_FACTOR = 2.0


def effective_mass_ratio(contact_mass_ratio: float, inv_mass: np.ndarray) -> float:
    """The contact_mass_ratio the air kernels get: 0 (their limit skipped) where it cannot bind, because no two
    moving particles' masses are that far apart (kinematic particles count as none); the limit would leave
    every inverse mass as it is, so the result is the same bit for bit, without its cost (a 3D CPU frame of
    equal masses: 5 %)."""
    moving = inv_mass[inv_mass > 0.0]
    if contact_mass_ratio <= 0.0 or moving.size == 0:
        return 0.0
    # margin: the kernel compares w against w_heaviest * ratio in float32
    return contact_mass_ratio if float(moving.max()) > 0.999 * contact_mass_ratio * float(moving.min()) else 0.0


def locality_order(elements: np.ndarray) -> np.ndarray:
    """Element ids sorted by their lowest particle (stable): neighbouring ids then share particles."""
    return np.argsort(np.asarray(elements).min(axis=1), kind="stable").astype(np.int32)


class Solver:
    def __init__(self, model: Model, settings: SolverSettings | None = None):
        """``settings``: default SolverSettings(), the defaults of ``airmesh run``."""
        self.model = model
        self.settings = settings = SolverSettings() if settings is None else settings
        dev = model.device
        self._delta = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev)
        self._count = wp.zeros(model.num_particles, dtype=wp.int32, device=dev)
        # how far the air pushed each particle this substep, as vectors, for Coulomb friction: against kinematic geometry
        # (collider_friction's bound) and between free objects (object_friction's: constraints.record_push); the air kernels get the empty arrays while it is off, and record nothing
        self.coulomb = settings.collider_friction > 0.0 or settings.object_friction > 0.0
        self._push, self._no_push = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev), wp.zeros(0, dtype=wp.vec3, device=dev)
        self._net_push, self._no_net_push = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev), wp.zeros(0, dtype=wp.vec3, device=dev)
        # jacobi with object_friction: an air sweep's net corrections, of which its apply adds the part it moves by
        # (integrate.take_net_push); None elsewhere (the other solvers record the moves they make)
        on_jacobi = settings.mode == "jacobi" and settings.object_friction > 0.0
        self._net_sweep = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev) if on_jacobi else None
        # the same for the push against kinematic geometry (collider_friction's bound); the apply's arguments
        self._push_sweep = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev) if settings.mode == "jacobi" and self.coulomb else None
        net = (self._no_net_push, self._no_net_push) if self._net_sweep is None else (self._net_sweep, self._net_push)
        self._sweep_pushes = None if self._push_sweep is None else [*net, self._push_sweep, self._push]
        self._dv_coulomb = wp.zeros(model.num_particles, dtype=wp.vec3, device=dev)
        self._count_coulomb = wp.zeros(model.num_particles, dtype=wp.int32, device=dev)
        owner = particle_owners(list(model.objects) + list(model.colliders), model.num_particles)  # which object or collider a particle is of
        self._owner = wp.array(owner, dtype=wp.int32, device=dev)
        self._graphs: dict = {}
        self.block = None  # block_solver.BlockSubsteps, set last
        self._structs = StructMemo()  # the launches' struct arguments, filled once
        self.control = model.control()  # the kinematic targets used when a call passes none
        # the scripted colliders' transforms at the coming frame's end (frame_velocities)
        kin = model.kinematics
        self._layout = None  # the scripted colliders' motions and bodies (_kinematic_layout)
        self._frame_end = wp.zeros(kin.num_bodies, dtype=wp.transform, device=dev) if kin is not None else None
        self._frame_end_row = None  # (time, its transforms: a row of a control's kinematic_xforms) set_kinematics wrote
        self._rows_ahead = None  # (times, host transforms) frame_velocities computed for the coming set_kinematics
        self._frame_kinematics = None  # frame_velocities' struct of the scripted particles
        # gs launches once per color on GPUs; the CPU runs one launch over the colored order (same arithmetic,
        # see _project). Tests set this on the CPU to check the per-color launches against the single one.
        self.per_color_launches = dev.is_cuda
        # Jacobi in the color-sorted order instead of locality order (benchmarks/bench_sweep_order.py compares the two)
        self.jacobi_color_order = False
        self._locality: dict = {}  # id(constraint set) -> its locality order (_locality_order)
        self._colored: dict = {}  # id(constraint set) -> its ColoredCopy (_colored_copy)
        self.colored_copies = True  # False: launch through the order instead (benchmarks/bench_sweep_order.py)
        # only the air is recolored while stepping (2D remeshing; 3D flips call air_recolored first)
        self._ranges = {id(cs): ColorRanges(cs.offsets, cs.count, dev, recolored=cs is model.air and model.dimension == 2)
                        for cs in self._constraint_sets()}
        # the air elements of each particle, for the per-particle friction gather (no atomics)
        self.air_incidence = Incidence(model.air.elements, model.num_particles, dev)
        self._contact_target = wp.zeros(model.air.count, dtype=wp.vec3, device=dev)  # per air element (friction)
        self._contact = wp.zeros(model.air.count, dtype=wp.int32, device=dev)
        self._air_arrays = self._air_arrays_now()  # the air's device arrays the launches hold (topology_changed)
        # jacobi_gather: the air swept one thread per particle, gathering its corners' corrections (kernels/air_gather.py);
        # benchmarks/bench_air_sweep.py switches it to time both sweeps at one state
        self.gathers_air = settings.mode == "jacobi" and settings.jacobi_gather
        # deterministic jacobi: each constraint stores its corrections per (constraint, slot); particles gather them
        self._stored = {}
        if settings.mode == "jacobi" and settings.deterministic:
            for cs in [c for c in self._constraint_sets() if not (c is model.air and self.gathers_air)]:
                rows = self.air_incidence if cs is model.air else Incidence(cs.elements, model.num_particles, dev)
                n = 4 * cs.count
                self._stored[id(cs)] = (rows, wp.zeros(n, dtype=wp.vec3, device=dev), wp.zeros(n, dtype=wp.int32, device=dev))
        self._particles = ParticleSweep(model, self.air_incidence) if settings.mode == "vgs" else None
        self._chebyshev = chebyshev_of(settings, model.num_particles, dev)  # chebyshev_rho > 0 (jacobi): its iterates and weights
        # the air elements: triangles in 2D, tetrahedra in 3D (same calling convention)
        self._air_kernel = ck.solve_air_tets if model.dimension == 3 else ck.solve_air_triangles
        self.mass_ratio = effective_mass_ratio(settings.contact_mass_ratio, model.inv_mass_np)
        # 2D object triangles: the air's unilateral constraint C = 2A >= object_min_area * 2 A_rest, projected
        # once a substep after the air passes (the XPBD area constraint alone lets a crushed body fold through
        # itself; projected after every iteration and air pass it cost 15 % of the stack scene's frame)
        self._object_min = None
        if model.areas is not None and settings.object_min_area > 0.0:
            c_min = 2.0 * settings.object_min_area * model.areas.rest.numpy()
            self._object_min = wp.array(c_min.astype(np.float32), dtype=wp.float32, device=dev)
        self._uses: dict = {}
        # small 2D gs scenes: whole substeps as one block launch (block_solver.py) instead of a launch per color
        self.block = BlockSubsteps(self, AIR_CONTACT_FACTOR) if block_solver.wanted(settings, model) else None
        # Capturing costs more than launching (on the CPU, Warp's graph capture records each launch at some
        # 30x its launch cost; replay is nearly free), so a loop is captured only once the topology has
        # stayed the same for this many calls: at once on CUDA, after a while on the CPU.
        self.capture_after = 2 if model.device.is_cuda else 24

    def _air_arrays_now(self) -> tuple:
        air = self.model.air
        return (air.elements_wp, air.rest, air.c_min, air.natural)

    def _constraint_sets(self) -> list[ConstraintSet]:
        m = self.model
        return [cs for cs in (m.distances, m.areas, m.air) if cs is not None]

    @property
    def recaptures(self) -> int:
        """How often remeshing outgrew a color's launch capacity (each forced a new graph capture)."""
        return sum(r.grown for r in self._ranges.values())

    @property
    def particle_colors(self) -> int | None:
        return self._particles.num_colors if self._particles is not None else None

    def launches_per_substep(self) -> int:
        """Kernel launches the solver issues a substep (what a captured graph replays), from the launch layout;
        2D flips on the device (device_flips.py) add 3 a round, 2 rounds a remesh."""
        m, s = self.model, self.settings
        if self.block is not None:
            return 1  # one block launch runs a chunk of substeps (all of a frame's between two device flips)
        fixed = 2 + (m.drivers is not None) + (m.kinematics is not None)  # predict, kinematics, drive, velocities
        if s.air_friction > 0.0 or self.coulomb:
            fixed += 3 + self.coulomb
        def sweep(cs):
            if s.mode in ("gs", "vgs") and self.per_color_launches:
                return self._ranges[id(cs)].launches
            return 1 + (s.mode == "jacobi") + (id(cs) in self._stored)  # jacobi applies its deltas after each kind (and gathers them)
        if self._object_min is not None:
            fixed += sweep(m.areas)
        if self._particles is not None:
            per_sweep = self._particles.ranges.launches if self.per_color_launches else 1
            return fixed + (s.iterations + s.air_passes + self._particles.catches_up) * per_sweep
        kinds = [cs for cs in (m.distances, m.areas) if cs is not None]
        objects = sum(sweep(cs) for cs in kinds)
        if s.mode == "jacobi" and kinds:
            objects -= len(kinds) - 1  # the object kinds share one apply (_iterate)
        restarts = self._chebyshev is not None and self.settings.chebyshev_air == "restart"
        fixed += (self._chebyshev is not None) + restarts  # the copies starting its sequences (substep)
        if self._chebyshev is not None and self._push_sweep is not None:  # take_net_pushes before each accelerated apply
            fixed += s.iterations + (s.air_passes if s.chebyshev_air != "plain" else 0)
        return fixed + s.iterations * (objects + sweep(m.air)) + s.air_passes * sweep(m.air)

    def invalidate_graphs(self) -> None:
        """Forgets every captured graph (their launches no longer match the model), and the block's struct arguments."""
        self._graphs.clear()
        self._uses.clear()
        if self.block is not None:
            self.block.forget()

    def air_recolored(self) -> None:
        """The air will be recolored while stepping (3D flips): its colors launch with slack, as in 2D."""
        air = self.model.air
        self._ranges[id(air)] = ColorRanges(air.offsets, air.count, self.model.device, recolored=True)
        self._colored.pop(id(air), None)
        air.write_packed(self.air_incidence, self._ranges[id(air)])
        self.invalidate_graphs()

    def slot_air(self, room: int, replica_of=None) -> ColorRanges:
        """The 2D air's colors in a slotted layout and its incidence rows with ``room`` free slots each, for
        the device flips (device_flips.py), which recolor and rewrite rows in place; returns the layout.
        ``replica_of`` (each air triangle's replica): slots per color and replica (launch_ranges.py)."""
        air, dev = self.model.air, self.model.device
        # the layout writes the rows and the device's order with its slots: one upload (topology_changed)
        self.air_incidence = Incidence(air.elements, self.model.num_particles, dev, room=room, on_layout=True)
        r = self._ranges[id(air)] = ColorRanges(air.offsets, air.count, dev, order=air.order_host, group_of=replica_of, rows=self.air_incidence)
        air.order = r.order
        self.invalidate_graphs()
        return r

    def grow_air_layout(self) -> None:
        """More room in the slotted air colors (a block filled up mid-frame)."""
        air = self.model.air
        r = self._ranges[id(air)]
        r.grow(air.offsets, air.order_host)
        air.order = r.order
        self.invalidate_graphs()

    def topology_changed(self) -> None:
        """Called after remeshing rewrote the air elements and their coloring, in place.

        Every launch reads the rewritten arrays through the same pointers, and the per-color launches of
        ``gs`` on CUDA run at a fixed capacity (launch_ranges.py), so captured graphs stay valid unless a
        color outgrew its capacity, or (3D flips) the number of air tets changed: the air's arrays are then
        new ones, and so are the per-element buffers here.
        """
        air = self.model.air
        # new air arrays (3D flips: another count, or the first pass moved them into one buffer, remesh3d.pack_air)
        resized = self._contact.shape[0] != air.count or any(a is not b for a, b in zip(self._air_arrays, self._air_arrays_now()))
        # on the device here, or with a slotted layout by its update next, or with the 3D air's buffer after both
        self.air_incidence.update(air.elements)
        r = self._ranges[id(air)]
        # a slotted layout is laid out from the color-sorted order that every recoloring writes (its host copy)
        fits = r.update(air.offsets, air.count, air.order_host if r.slotted else None)
        if r.slotted:  # the device's order: the layout's (a new array where the layout grew)
            air.order = r.order
        air.write_packed(self.air_incidence, r)  # 3D flips: the air, its rows and ranges in one upload
        resized = resized or any(a is not b for a, b in zip(self._air_arrays, self._air_arrays_now()))
        self._air_arrays = self._air_arrays_now()
        if resized:
            dev = self.model.device
            self._contact_target = wp.zeros(air.count, dtype=wp.vec3, device=dev)
            self._contact = wp.zeros(air.count, dtype=wp.int32, device=dev)
            if id(air) in self._stored:
                self._stored[id(air)] = (self.air_incidence, wp.zeros(4 * air.count, dtype=wp.vec3, device=dev),
                                         wp.zeros(4 * air.count, dtype=wp.int32, device=dev))
        if id(air) in self._locality and not resized:
            upload(self._locality[id(air)], locality_order(air.elements))
        # a set launched from its colored copy changed (flips recolor the air first, so not today): the copy is
        # stale; the next advance copies it anew before any capture (_prepare_orders)
        stale_copy = self._colored.pop(id(air), None) is not None
        if self._particles is not None:
            fits = self._particles.recolor() and fits
        if self.block is not None:
            self.block.topology_changed()
        # a grown layout has new arrays: stale in the captured launches that read them (per-color launches, a slotted
        # layout, the block); the CPU's one launch over the whole order reads no capacity
        reads_layout = self.per_color_launches or r.slotted or self.block is not None
        if resized or stale_copy or (not fits and reads_layout):
            self.invalidate_graphs()

    # -- kinematics ------------------------------------------------------------------------------

    def _transforms(self, times) -> np.ndarray:
        """(len(times), bodies, 7) scripted transforms of the moving colliders at times [s].

        A batch has a scripted collider per replica and this runs every substep: the motions of one
        BatchedMotion class (several of them: a batch's replicas) are evaluated at once by that class, the
        others one call each (motion.transform_rows), the same floats either way.
        """
        groups, animated, bodies = self._kinematic_layout()
        host = np.zeros((len(times), bodies, 7), dtype=np.float32)
        for cls, motions, pivots, pivot_array, ids in groups:
            rows = None if cls is None else batched_transform_rows(cls, motions, pivot_array, times)
            host[:, ids] = transform_rows(motions, pivots, times) if rows is None else rows
        for animation, b, count in animated:  # one body per vertex, at its animated position, unrotated
            for s, t in enumerate(times):
                host[s, b : b + count, :3] = animation(t)
            host[:, b : b + count, 6] = 1.0
        return host

    def _kinematic_layout(self):
        """The scripted colliders in groups (BatchedMotion class or None, motions, pivots as tuples and as an
        array, body ids), the animated ones as (animation, first body, bodies), and the number of bodies:
        kinematic_bodies' order, computed once. A class of one motion only (a run of its own) is called as the others."""
        if self._layout is None:
            rigid, animated = {}, []
            b = 0
            for col in self.model.kinematics.colliders:
                if col.animation is not None:
                    animated.append((col.animation, b, col.count))
                    b += col.count
                else:
                    cls = type(col.motion) if isinstance(col.motion, BatchedMotion) else None
                    rigid.setdefault(cls, []).append((col.motion, col.pivot, b))
                    b += 1
            for cls in [c for c, members in rigid.items() if c is not None and len(members) == 1]:
                rigid.setdefault(None, []).extend(rigid.pop(cls))
            groups = [(cls, [m for m, _, _ in members], [p for _, p, _ in members], np.array([p for _, p, _ in members], dtype=np.float64),
                       np.array([k for _, _, k in members], dtype=np.int64)) for cls, members in rigid.items()]
            self._layout = (groups, animated, b)
        return self._layout

    def set_kinematics(self, t0: float, dt: float, substeps: int, control: Control | None = None, frame_end: float | None = None) -> None:
        """Writes the scripted transforms of the next ``substeps`` substeps starting at time t0 [s] into
        ``control`` (default: the solver's own), with one upload. Its device array only grows (rows past
        ``substeps`` are unused), so that frames of fewer substeps keep the captured graphs. ``frame_end``: also
        the transforms at that time [s], in the row after them, where frame_velocities finds them (the next
        frame's substep bound, at the end of this one) instead of uploading them itself."""
        kin = self.model.kinematics
        if kin is None:
            return
        control = self.control if control is None else control
        times = [t0 + (s + 1) * dt for s in range(substeps)] + ([] if frame_end is None else [frame_end])
        ahead, self._rows_ahead = self._rows_ahead, None
        host = ahead[1] if ahead is not None and ahead[0] == times else self._transforms(times)
        if control.kinematic_xforms is None or control.kinematic_xforms.shape[0] < len(times):
            control.kinematic_xforms = wp.array(host, dtype=wp.transform, device=self.model.device)
            self.invalidate_graphs()
        else:
            upload_rows(control.kinematic_xforms, host, len(times))
        self._frame_end_row = None if frame_end is None else (frame_end, control.kinematic_xforms[substeps])

    def motion_changed(self) -> None:
        """A scripted collider's motion changed (a frame hook): the transforms computed ahead (the frame end's that
        set_kinematics wrote, the substeps' that frame_velocities made) are stale."""
        self._frame_end_row = None
        self._rows_ahead = None

    def frame_velocities(self, state: State, frame_dt: float, out: wp.array, substeps_likely: int | None = None) -> wp.array:
        """``out`` = the particles' velocities, with the scripted particles' mean velocity over the coming frame
        of length frame_dt [s] instead of their last one (what the substep bound reads). ``substeps_likely``: the
        substeps the coming frame will likely take; their transforms are computed in the same call as the frame
        end's, for set_kinematics to take where the frame takes that many (one pass over a batch's motions, not two).
        Without scripted particles: ``state.v`` itself (read only; no copy)."""
        kin = self.model.kinematics
        if kin is None:
            return state.v
        wp.copy(out, state.v)
        t = state.time + frame_dt
        if self._frame_end_row is not None and self._frame_end_row[0] == t:
            end = self._frame_end_row[1]  # set_kinematics wrote them with the substeps' transforms
        else:
            end = self._frame_end
            dt = None if substeps_likely is None else frame_dt / substeps_likely  # as the Simulation's substep
            ahead = [] if dt is None else [state.time + (s + 1) * dt for s in range(substeps_likely)]
            host = self._transforms(ahead + [t])
            upload(end, host[-1])
            self._rows_ahead = (ahead, host[:-1]) if ahead else None
        if self._frame_kinematics is None:  # its arrays are the model's: filled once
            self._frame_kinematics = kinematics_of(kin, None)
        wp.launch(ik.kinematic_frame_velocities, dim=kin.particle.shape[0],
                  inputs=[self._frame_kinematics, end, state.x, 1.0 / frame_dt], outputs=[out], device=self.model.device)
        return out

    # -- constraint projection -------------------------------------------------------------------

    def _project(self, kernel, cs: ConstraintSet, params, p) -> None:
        """Launches one constraint kernel in the current mode (see kernels/constraints.py) on the particles ``p``:
        ``params`` are the set's ck.Xpbd or ck.Unilateral."""
        dev = self.model.device
        r = self._ranges[id(cs)]
        colored = self._colored_copy(cs)

        def launch(dim, color, acc, p=p):
            # Colored order for gs; Jacobi in locality order (_locality_order); the serial reference walks
            # constraints in id order, which differs from the colored sweep, so that gs is checked against an
            # independent Gauss-Seidel ordering.
            slotted = r.slotted and acc == ck.GS  # the device flips' layout (slots < 0 are empty)
            elements = cs.elements_wp
            if acc == ck.GS and colored is not None and color is not None:
                order, elements = colored.order, colored.elements_wp
            elif acc == ck.GS:
                order = r.slots if slotted else cs.order
            elif acc == ck.SERIAL:
                order = cs.natural
            else:
                order = cs.order if self.jacobi_color_order else self._locality_order(cs)
            first, stop = (0, r.launch_count if slotted else cs.count) if color is None else r.bounds(color)
            wp.launch(kernel, dim=dim, inputs=[self._structs(launch_of, order, r.ranges, first, stop, acc), elements, params, p], device=dev)

        mode = self.settings.mode
        if mode == "vgs":  # a launch of vgs outside its particle sweep (_object_minimum): colored as gs
            mode = "gs"
        if mode == "gs" and not self.per_color_launches:
            # Warp's CPU backend runs a launch's threads one after another in index order, so one launch over
            # the color-sorted order does exactly the arithmetic of one launch per color, at one launch's cost.
            launch(r.launch_count, None, ck.GS)
        elif mode == "gs":
            for c, capacity in enumerate(r.capacity):
                launch(capacity, c, ck.GS)
        elif mode == "jacobi" and id(cs) in self._stored:
            rows, stored, stored_count = self._stored[id(cs)]
            launch(cs.count, None, ck.STORED, particles_with(p, delta=stored, count=stored_count))
            push = self._sweep_push() if cs is self.model.air else self._no_push
            wp.launch(ik.gather_corrections, dim=self.model.num_particles, inputs=[rows_of(rows), stored, stored_count, particles_with(p, push=push)],
                      device=dev)
        elif mode == "jacobi":
            launch(cs.count, None, ck.ATOMIC)
        else:
            launch(1, None, ck.SERIAL)

    def _prepare_orders(self) -> None:
        """Makes the launches' colored copies and locality orders that are missing or stale before a loop that may
        be captured: made inside a capture, their uploads would be recorded from a staging buffer, not done."""
        for cs in self._constraint_sets():
            self._colored_copy(cs)
            if self.settings.mode == "jacobi" and not self.jacobi_color_order:
                self._locality_order(cs)

    def _colored_copy(self, cs: ConstraintSet) -> ColoredCopy | None:
        """The set copied in color order where gs launches it per color and it is never recolored (colored_copy.py),
        else None. Made before a loop is run (_prepare_orders); the air's is dropped when it is to be recolored
        (air_recolored) or its topology changes (topology_changed)."""
        if (not self.colored_copies or self.settings.mode != "gs" or not self.per_color_launches or self.block is not None
                or cs is self.model.areas or self._ranges[id(cs)].recolored):
            return None
        copy = self._colored.get(id(cs))
        if copy is None:
            copy = self._colored[id(cs)] = ColoredCopy(cs)
        return copy

    def _set_params(self, cs: ConstraintSet):
        """Where a set's per-element parameters are read from: its ColoredCopy or the set itself."""
        copy = self._colored_copy(cs)
        return cs if copy is None else copy

    def _locality_order(self, cs: ConstraintSet) -> wp.array:
        """The order Jacobi launches ``cs`` in: by each element's lowest particle, so that a warp's threads gather
        and sum into few cache lines (the Cat Walk's air: 14 lines of 128 bytes a warp against 103 in the
        color-sorted order, where a color's elements share no particle). Rewritten in place when remeshing keeps
        the count (topology_changed), so that captured graphs stay valid."""
        order = self._locality.get(id(cs))
        if order is None or order.shape[0] != cs.count:
            order = self._locality[id(cs)] = wp.empty(cs.count, dtype=wp.int32, device=self.model.device)
            upload(order, locality_order(cs.elements))
        return order

    def _project_air(self, p, omega: float | None = None) -> None:
        """One sweep of the air constraints (triangles in 2D, tets in 3D); ``omega``: its Chebyshev blend weight
        (None: a plain sweep)."""
        cs = self.model.air
        air = self._structs(unilateral_of, self._set_params(cs).c_min, self.mass_ratio, self._sweep_push())
        if self.gathers_air:
            rows = self._structs(rows_at, self.air_incidence.start, self.air_incidence.codes)
            gather = ag.gather_air_tets if self.model.dimension == 3 else ag.gather_air_triangles
            wp.launch(gather, dim=self.model.num_particles, inputs=[rows, cs.elements_wp, air, p], device=self.model.device)
        else:
            self._project(self._air_kernel, cs, air, p)
        self._apply_jacobi(p.x, omega, air=True)

    def _object_minimum(self, p) -> None:
        """The object triangles' unilateral minimum area (once a substep, after the air passes)."""
        if self._object_min is not None:
            self._project(self._air_kernel, self.model.areas, self._structs(unilateral_of, self._object_min, 0.0, self._no_push), p)
            self._apply_jacobi(p.x)

    def _air_push(self) -> wp.array:
        return self._push if self.coulomb else self._no_push

    def _sweep_push(self) -> wp.array:
        """Where an air sweep records its push: jacobi's sweep buffer, whose part the apply takes (_apply_jacobi)."""
        return self._air_push() if self._push_sweep is None else self._push_sweep

    def _apply_jacobi(self, x, omega: float | None = None, air: bool = False) -> None:
        """Jacobi: applies a sweep's summed corrections to ``x``; ``air``: an air sweep's, whose net push the apply
        takes where Coulomb friction records them (integrate.take_net_push)."""
        dev, relaxation, n = self.model.device, self.settings.relaxation, self.model.num_particles
        takes = air and self._sweep_pushes is not None
        if omega is not None:  # chebyshev_rho > 0: the sweep ends a step of the Chebyshev sequence
            c = self._chebyshev
            if takes:
                wp.launch(ik.take_net_pushes, dim=n, inputs=[self._count, relaxation * omega, *self._sweep_pushes], device=dev)
            wp.launch(ik.apply_chebyshev_deltas, dim=n, inputs=[self._delta, self._count, relaxation, omega, c.last, c.older], outputs=[x], device=dev)
        elif takes:
            wp.launch(ik.apply_air_deltas, dim=n, inputs=[self._delta, self._count, relaxation, *self._sweep_pushes], outputs=[x], device=dev)
        elif self.settings.mode == "jacobi":
            wp.launch(ik.apply_jacobi_deltas, dim=n, inputs=[self._delta, self._count, relaxation], outputs=[x], device=dev)

    def _sweep_particles(self, p, dt: float, part: int) -> None:
        ps, m = self._particles, self.model
        unilateral = self._structs(unilateral_of, m.air.c_min, self.mass_ratio, self._air_push())
        inputs = ps.inputs(1.0 / (dt * dt), part, unilateral, self.settings.relaxation)
        r = ps.ranges
        bounds = [r.bounds(c) for c in range(len(r.capacity))] if self.per_color_launches else [(0, ps.count)]
        dims = r.capacity if self.per_color_launches else [ps.count]  # the CPU: one launch over the colored order, as gs
        for dim, (first, stop) in zip(dims, bounds):
            wp.launch(pk.solve_particles, dim=dim, inputs=[self._structs(launch_of, ps.order, r.ranges, first, stop, ck.GS), *inputs, p], device=m.device)

    def _iterate(self, p, dt: float, omega: float | None = None) -> None:
        if self._particles is not None:
            self._sweep_particles(p, dt, pk.EVERY)
            return
        m = self.model
        inv_dt_sq = 1.0 / (dt * dt)
        if m.distances is not None:
            d, src = m.distances, self._set_params(m.distances)
            self._project(ck.solve_distances, d, self._structs(xpbd_of, src.rest, src.compliance, src.lambdas, inv_dt_sq), p)
        if m.areas is not None:
            a = m.areas
            self._project(ck.solve_triangle_areas, a, self._structs(xpbd_of, a.rest, a.compliance, a.lambdas, inv_dt_sq), p)
        self._apply_jacobi(p.x)
        # Air last, so that each iteration ends with the collision constraints as satisfied as possible.
        self._project_air(p, omega)

    # -- stepping --------------------------------------------------------------------------------

    def substep(self, state: State, dt: float, k: int = 0, control: Control | None = None) -> None:
        """Advances one substep of length dt [s]; ``k`` indexes the kinematic transforms of ``control``
        (default: the solver's own, see set_kinematics)."""
        m, s, dev = self.model, self.settings, self.model.device
        control = self.control if control is None else control
        if m.drivers is not None:
            d = m.drivers
            wp.launch(ik.drive_spin, dim=len(d.drivers), inputs=[drivers_of(d)], outputs=[state.x, state.v], device=dev)
        p = particles_of(self, state)
        # the sweeps' particles: jacobi with object_friction sums each air sweep's net corrections apart (_apply_jacobi)
        sweeps = p if self._net_sweep is None else particles_with(p, net_push=self._net_sweep)
        wp.launch(ik.predict_positions, dim=m.num_particles, inputs=[p, wp.vec3(0.0, s.gravity, 0.0), s.damping, dt], device=dev)
        if m.kinematics is not None:
            kin = m.kinematics
            wp.launch(ik.apply_kinematics, dim=kin.particle.shape[0], inputs=[kinematics_of(kin, control.kinematic_xforms), k], outputs=[state.x], device=dev)
        for cs in (m.distances, m.areas):
            if cs is not None:
                self._set_params(cs).lambdas.zero_()
        if self._particles is not None:
            self._particles.zero_lambdas()
        if self.coulomb:
            self._push.zero_()
            self._net_push.zero_()
        iteration_omegas, pass_omegas = [None] * s.iterations, [None] * s.air_passes
        if self._chebyshev is not None:
            iteration_omegas, pass_omegas = self._chebyshev.iterations, self._chebyshev.passes
            wp.copy(self._chebyshev.last, state.x)  # the sequence's q(0)
        for omega in iteration_omegas:
            self._iterate(sweeps, dt, omega)
        if self._chebyshev is not None and s.chebyshev_air == "restart":
            wp.copy(self._chebyshev.last, state.x)
        if self._particles is not None and self._particles.catches_up:  # vgs: the object constraints' steps each particle still owes
            self._sweep_particles(p, dt, pk.CATCH_UP)
        # Extra sweeps of the air constraints alone: where object constraints and collisions still disagree
        # after the iterations, the objects stay slightly deformed rather than passing through each other.
        for omega in pass_omegas:
            if self._particles is not None:
                self._sweep_particles(p, dt, pk.AIR_ONLY)
            else:
                self._project_air(sweeps, omega)
        self._object_minimum(p)  # once a substep, last: it only acts on a triangle about to fold
        wp.launch(ik.update_velocities, dim=m.num_particles, inputs=[p, 1.0 / dt], device=dev)
        if s.air_friction > 0.0 or self.coulomb:
            f, air = friction_of(self, AIR_CONTACT_FACTOR, dt), m.air
            wp.launch(fk.air_contact_targets, dim=air.count, inputs=[air.elements_wp, air.c_min, f, p], device=dev)
            wp.launch(fk.damp_air_contacts, dim=m.num_particles, inputs=[air.elements_wp, f, p], device=dev)
            wp.launch(ik.apply_jacobi_deltas, dim=m.num_particles, inputs=[self._delta, self._count, 1.0], outputs=[state.v], device=dev)
            if self.coulomb:
                wp.launch(ik.apply_jacobi_deltas, dim=m.num_particles, inputs=[self._dv_coulomb, self._count_coulomb, 1.0], outputs=[state.v], device=dev)

    def advance(self, state: State, dt: float, substeps: int, first: int = 0, control: Control | None = None,
                after=None, every: int = 0, block_flips=None) -> None:
        """Runs substeps first..first+substeps-1 of ``control``'s transforms, as one captured graph; ``after``
        (launches only, e.g. the device flips) runs after every ``every`` of them and after the last, inside the
        graph. ``block_flips`` (DeviceFlips.block_flips, with ``self.block``): the device flips inside the block
        launch instead, which then runs all the substeps."""
        dev = self.model.device
        control = self.control if control is None else control
        key = (id(state.x), id(control), dt, substeps, first, every if after is not None else 0, block_flips is not None)

        def run():
            if self.block is not None:
                chunk = every if after is not None else substeps
                for k in range(0, substeps, chunk):
                    self.block.launch(state, dt, first + k, min(chunk, substeps - k), control, block_flips)
                    if after is not None:
                        after()
                return
            for k in range(substeps):
                self.substep(state, dt, first + k, control)
                if after is not None and ((k + 1) % every == 0 or k == substeps - 1):  # as the host's chunks: the last one too
                    after()

        self._prepare_orders()
        uses = self._uses[key] = self._uses.get(key, 0) + 1
        if self.settings.use_graph and (key in self._graphs or uses >= self.capture_after):
            graph = self._graphs.get(key)
            if graph is None:
                with wp.ScopedCapture(device=dev) as capture:
                    run()
                graph = self._graphs[key] = capture.graph
            wp.capture_launch(graph)
        else:
            run()
        state.time += dt * substeps
