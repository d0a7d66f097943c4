"""2D edge flips on the device, every substep, with no read-back (kernels/flips.py).

The host remesher (remesh.py) reads the candidates back every substep, which on a GPU is a synchronizing
round trip per substep and most of a small 2D scene's frame. Here the flips are marked, chosen and applied
by kernels, inside the captured substep loop: each flip recolors its two triangles (the smallest color no
triangle around them has), moves them to their colors' blocks of the slotted launch layout
(launch_ranges.py) and rewrites its vertices' incidence rows in place (incidence.py, rows with room). Once
a frame ``pull`` brings the topology back to the host (Remesher, the air's host copies), where the colors are
laid out afresh and the rows rebuilt with room. A color block that filled up mid-frame (``overflowed``) means
the frame must run again: its layout then has more room.

The flips follow the host remesher's rule (flip_gain, then its float64 re-check) but are chosen
differently: a round flips the best candidates that share no vertex (the host: no triangle, greedily, until
nothing improves), ``DEVICE_ROUNDS`` rounds a remesh. Trajectories therefore differ from the host path's.

The quality floor stays on the device too (``below_floor``, kernels/floor_flips.py): at the frame's end, the
replicas whose minimum quality is below their ``quality_floor`` get more rounds, decided by the device, and a
count of the flips the host's rule would still make there comes back with the frame's ``pull``; only where it
is not 0 does the simulation flip again (Simulation._floor_on_device).
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .coloring import color_groups
from .errors import InputError
from .kernel_args import fill
from .kernels import block as kb
from .kernels import flips as kf
from .kernels import floor_flips as ff
from .kernels import remesh as kr
from .launch_ranges import SLOTTED_SPARE_COLORS
from .readback import Readback
from .transfer import upload

DEVICE_ROUNDS = 2  # flip rounds per remesh (the host path's last round mostly finds nothing: 1.1-1.8 a call)
ROW_ROOM = 4  # free slots per incidence row: triangles a vertex may gain between two frames' re-layouts
# flip rounds at a frame's end in the replicas below their quality floor (below_floor), and how often they run
# again on the frame's new layout while they leave flips undone (Simulation._floor_on_device), before the host
# remesher does the rest
FLOOR_ROUNDS = 2
FLOOR_RETRIES = 2


class DeviceFlips:
    """The flips of ``remesher``'s mesh (the air of ``model``) on the device, in the layout of ``solver``."""

    def __init__(self, remesher, model, solver, replica_of_air: np.ndarray, num_replicas: int):
        self.remesher, self.model = remesher, model
        self.device = dev = model.device
        air = model.air
        # the block solver runs a batch's replicas in blocks of their own: slots per color and replica
        grouped = solver.block is not None and num_replicas > 1
        self.ranges = solver.slot_air(ROW_ROOM, replica_of_air if grouped else None)
        self.rows = solver.air_incidence
        n = model.num_particles
        rem = remesher
        self.candidates = wp.array(rem._candidates, dtype=wp.int32, device=dev)
        # each replica's candidates, contiguous (edges are numbered by their vertices, replicas' ids are contiguous)
        of_edge = replica_of_air[rem.edge_triangles[rem._candidates, 0]] if rem._candidates.size else np.zeros(0, np.int64)
        assert np.all(np.diff(of_edge) >= 0)
        spans = np.searchsorted(of_edge, np.arange(num_replicas + 1)).astype(np.int32)
        self.candidate_spans = wp.array(spans, dtype=wp.int32, device=dev)
        self.edge_vertices = wp.zeros(rem.edge_vertices.shape, dtype=wp.int32, device=dev)
        self.edge_triangles = wp.zeros(rem.edge_triangles.shape, dtype=wp.int32, device=dev)
        self.tri_edges = wp.zeros(rem.tri_edges.shape, dtype=wp.int32, device=dev)
        self.colors = wp.zeros(air.count, dtype=wp.int32, device=dev)
        self.fraction = wp.zeros(air.count, dtype=wp.float64, device=dev)
        self.replica_of = wp.array(replica_of_air.astype(np.int32), dtype=wp.int32, device=dev)
        self.keys = wp.zeros(max(rem._candidates.size, 1), dtype=wp.int64, device=dev)
        self.claims = wp.zeros(n, dtype=wp.int64, device=dev)
        self.ahead = wp.zeros(n, dtype=wp.vec3, device=dev)
        self.counts = wp.zeros(1 + num_replicas, dtype=wp.int32, device=dev)  # overflowed, then flips per replica
        self.gate = wp.zeros(num_replicas, dtype=wp.float32, device=dev)  # below_floor: each replica's minimum quality
        self.flippable = wp.zeros(num_replicas, dtype=wp.int32, device=dev)  # below_floor: flips the host could still do
        self.flippable_below_floor = np.zeros(num_replicas, np.int64)  # the last pull's copy of ``flippable``
        self._readback = None  # pull's read of the frame's topology
        self._pulling = False  # start_pull enqueued copies that pull has not read yet
        self._block_flips = None  # (key, the block's Flips struct)
        self._floor_launches = None  # (key, below_floor's recorded launches, their captured graph or None)
        self.reset()

    @classmethod
    def wanted(cls, settings, model, remesher, solver, scene_name: str, replica_of_air: np.ndarray, num_replicas: int):
        """The flips on the device where ``remesh_on`` asks for them (auto: on CUDA) and they apply (2D, remeshing
        at an interval, ``gs``, at most 64 launch colors: a flip's forbidden colors are one 64-bit mask), else None.
        remesh_on=device where they do not apply is an InputError."""
        s = settings
        wanted = s.remesh_on == "device" or (s.remesh_on == "auto" and model.device.is_cuda)
        if not wanted or model.dimension != 2 or remesher is None or s.remesh_interval == 0:
            return None
        colors = len(model.air.offsets) - 1 + SLOTTED_SPARE_COLORS
        if s.mode != "gs" or colors > kf.MAX_COLORS:
            if s.remesh_on == "device":
                why = f"solver {s.mode}" if s.mode != "gs" else f"{colors} air colors"
                raise InputError(f"scene '{scene_name}': remesh_on=device needs solver gs and at most {kf.MAX_COLORS} air colors, not {why}")
            return None
        return cls(remesher, model, solver, replica_of_air, num_replicas)

    def reset(self) -> None:
        """Uploads the host topology (after host flips, a restore, or a pull), in place."""
        rem, air = self.remesher, self.model.air
        upload(self.edge_vertices, rem.edge_vertices.astype(np.int32))
        upload(self.edge_triangles, rem.edge_triangles.astype(np.int32))
        upload(self.tri_edges, rem.tri_edges.astype(np.int32))
        upload(self.colors, np.asarray(air.colors, np.int32))
        upload(self.fraction, np.asarray(air.min_fraction, np.float64))
        self.rest = air.rest.numpy().copy()  # the host copy a frame's start keeps (on the CPU .numpy() is the array itself)

    def _structs(self):
        """The kernels' view of the mesh (kf.FlipMesh) and of the air values a flip rewrites (kf.FlipAir)."""
        air, rows, r = self.model.air, self.rows, self.ranges
        mesh = fill(kf.FlipMesh(), edge_vertices=self.edge_vertices, edge_triangles=self.edge_triangles, tri_edges=self.tri_edges,
                    tris=air.elements_wp, row_start=rows.start, row_codes=rows.codes, colors=self.colors, slots=r.slots, pos=r.pos,
                    ranges=r.ranges, limits=r.limits, num_colors=r.launches, groups=r.groups)
        values = fill(kf.FlipAir(), rest=air.rest, fraction=self.fraction, c_min=air.c_min, replica_of=self.replica_of, counts=self.counts)
        return mesh, values

    def _ahead_of(self, x: wp.array, v: wp.array, lookahead: float) -> wp.array:
        if lookahead <= 0.0:
            return x
        wp.launch(kr.predict_ahead, dim=x.shape[0], inputs=[x, v, lookahead], outputs=[self.ahead], device=self.device)
        return self.ahead

    def launch(self, x: wp.array, v: wp.array, lookahead: float, flip_quality: float, flip_hysteresis: float) -> None:
        """One remesh: DEVICE_ROUNDS rounds of marking, claiming and flipping (fixed launches: capturable)."""
        if self.candidates.shape[0] == 0:
            return
        dev = self.device
        ahead = self._ahead_of(x, v, lookahead)
        mesh, values = self._structs()
        k = self.candidates.shape[0]
        for _ in range(DEVICE_ROUNDS):
            self.claims.zero_()
            wp.launch(kf.mark_flips, dim=k, inputs=[self.candidates, mesh, x, ahead, flip_quality, flip_hysteresis],
                      outputs=[self.keys, self.claims], device=dev)
            wp.launch(kf.apply_flips, dim=k, inputs=[self.candidates, self.keys, self.claims, x, mesh, values], device=dev)

    def below_floor(self, x: wp.array, v: wp.array, lookahead: float, flip_quality: float, flip_hysteresis: float,
                    floors: wp.array, graph: bool = False) -> None:
        """The quality floor at a frame's end, decided on the device (kernels/floor_flips.py): in the replicas
        whose minimum air quality is below ``floors[r]``, FLOOR_ROUNDS more rounds of the same flips, then a count
        of the flips the host remesher's rule would still make there (``flippable_below_floor`` after ``pull``:
        only where it is > 0 and the quality stayed low can the host remesher do more). Fixed launches, no read;
        with ``graph``, replayed as one captured graph (captured again only when an array they read is new)."""
        if self.candidates.shape[0] == 0:
            return
        ahead = self._ahead_of(x, v, lookahead)
        key = (id(x), id(ahead), flip_quality, flip_hysteresis, id(floors), id(self.ranges.slots), id(self.rows.codes))
        if self._floor_launches is None or self._floor_launches[0] != key:  # packing the arguments costs more than the kernels
            self._floor_launches = (key, self._record_floor(x, ahead, flip_quality, flip_hysteresis, floors), None)
        _, launches, captured = self._floor_launches
        if not graph:
            for cmd in launches:
                cmd.launch()
            return
        if captured is None:
            with wp.ScopedCapture(device=self.device) as capture:
                for cmd in launches:
                    cmd.launch()
            captured = capture.graph
            self._floor_launches = (key, launches, captured)
        wp.capture_launch(captured)

    def _record_floor(self, x, ahead, flip_quality, flip_hysteresis, floors) -> list:
        """below_floor's launches, recorded: the gate's two, FLOOR_ROUNDS rounds of three, the count."""
        dev, air, k = self.device, self.model.air, self.candidates.shape[0]
        mesh, values = self._structs()

        def record(kernel, dim, inputs, outputs):
            return wp.launch(kernel, dim=dim, inputs=inputs, outputs=outputs, device=dev, record_cmd=True)

        gate = [record(ff.reset_gate, self.gate.shape[0], [], [self.gate]),
                record(ff.floor_gate, air.count, [air.elements_wp, x, self.replica_of], [self.gate])]
        gated = [self.candidates, mesh, values, x, ahead, flip_quality, flip_hysteresis, self.gate, floors]
        round_ = [record(ff.clear_claims, self.claims.shape[0], [], [self.claims]),
                  record(ff.mark_flips_below_floor, k, gated, [self.keys, self.claims]),
                  record(kf.apply_flips, k, [self.candidates, self.keys, self.claims, x, mesh, values], [])]
        return gate + round_ * FLOOR_ROUNDS + [record(ff.count_flippable_below_floor, k, gated, [self.flippable])]

    def block_flips(self, x: wp.array, every: int, lookahead: float, flip_quality: float, flip_hysteresis: float) -> kb.Flips:
        """The same remesh, every ``every`` substeps, inside the block launch (block_solver.py); the quality ahead
        is read from ``x`` itself without lookahead. Built once while its arrays stay the same (a grown layout
        has new slots)."""
        key = (id(x), every, lookahead, flip_quality, flip_hysteresis, id(self.ranges.slots))
        if self._block_flips is None or self._block_flips[0] != key:
            mesh, values = self._structs()
            fl = fill(kb.Flips(), on=1, every=every, rounds=DEVICE_ROUNDS, candidates=self.candidates, spans=self.candidate_spans,
                      keys=self.keys, claims=self.claims, ahead=self.ahead if lookahead > 0.0 else x, lookahead=lookahead,
                      quality=flip_quality, hysteresis=flip_hysteresis, mesh=mesh, air=values)
            self._block_flips = (key, fl)
        return self._block_flips[1]

    def start_pull(self) -> None:
        """Enqueues the copies ``pull`` reads, after the work issued so far; returns at once (the caller may
        issue more work, which then runs while ``pull`` waits)."""
        air = self.model.air
        if self._readback is None:  # one synchronizing read a frame, not one per array (the arrays never move)
            self._readback = Readback([self.counts, self.flippable, air.elements_wp, self.edge_vertices, self.edge_triangles,
                                       self.tri_edges, self.colors, self.fraction, air.rest], self.device)
        self._readback.start()
        self._pulling = True

    def pull(self) -> tuple[np.ndarray, bool]:
        """The frame's flips per replica (below_floor's included) and whether a color block overflowed; where it
        flipped, the host copies follow the device (Remesher, air elements, colors, rest and minimum fractions).
        The caller then lays the colors and rows out afresh (Simulation._air_rewritten -> Solver.topology_changed).
        Reads what ``start_pull`` enqueued (started here if it was not), below_floor's count included."""
        air = self.model.air
        if not self._pulling:
            self.start_pull()
        self._pulling = False
        counts, flippable, tris, ev, et, te, colors, fraction, rest = self._readback.result()
        counts = counts.astype(np.int64)
        flips, overflowed = counts[1:], bool(counts[0])
        if counts.any():
            self.counts.zero_()
        self.flippable_below_floor = flippable.astype(np.int64)
        if self.flippable_below_floor.any():
            self.flippable.zero_()
        if flips.sum() == 0:
            return flips, overflowed
        # copies: the pinned buffers are reused, and on the CPU they are the device arrays themselves
        tris = tris.astype(np.int32)
        self.remesher.adopt(tris, ev, et, te)
        air.elements = tris
        air.colors = colors.copy()
        air.min_fraction = fraction.copy()
        self.rest = rest.copy()
        order, offsets = color_groups(air.colors, int(air.colors.max()) + 1)
        # the host's copy only: the slotted layout writes the device's with its slots (Solver.topology_changed, next)
        air.order_host = order.astype(np.int32, copy=False)
        air.offsets = [int(o) for o in offsets]
        return flips, overflowed
