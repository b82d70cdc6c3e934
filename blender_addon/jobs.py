"""Long core work in Blender: a ``Job`` runs it synchronously or in a background thread, and ``JobOperator``
is the operator around it (Track, §3.2; Build Model, §2 and §3.1).

A job runs only core code (never ``bpy``), so it may run in a thread; at most one job of each kind runs at a
time (``running()``: a script or another thread may ``cancel()`` it). Invoked from the panel (not in
background mode) the operator starts the thread and polls it on a 0.1 s timer: Blender's progress indicator
(``wm.progress_*``) follows the job's ``fraction``, the panel's status its ``describe()``, Esc cancels, and the
operator's ``_finish`` runs in the main thread when the job ends. Called from a script (``execute``, or any
call in background mode) the job runs synchronously. Design: docs/blender.md.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Self, cast

import bpy

from ._core import FaceMapError

STEPS = 1000  # Blender's progress indicator counts 0..STEPS


class Cancelled(Exception):
    """Raised in a job's thread (by ``Job.check_cancel``) when the job has been cancelled."""


class Job:
    """One run of core work; a subclass does it in ``_work`` and has a ``fraction`` (0..1) and ``describe()``."""

    thread_name = "facemap-job"
    fraction = 0.0
    _running: list[Job] = []

    def __init_subclass__(cls, **kw: object) -> None:
        super().__init_subclass__(**kw)
        cls._running = []  # each kind of job its own: the job of that kind in progress, if any

    def __init__(self) -> None:
        self.error: str | None = None
        self.cancelled = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def running(cls) -> Self | None:
        """The job of this kind in progress (a script or another thread may ``cancel()`` it), or None."""
        return cast(Self, cls._running[0]) if cls._running else None  # a kind's list holds its own jobs

    def describe(self) -> str:
        """The panel's status while the job runs."""
        raise NotImplementedError

    def _work(self, progress: Callable[[float], None] | None) -> None:
        raise NotImplementedError

    def run(self, progress: Callable[[float], None] | None = None) -> None:
        """Do the work synchronously, ``progress(fraction)`` as it goes; sets ``error`` or ``cancelled``."""
        type(self)._running[:] = [self]
        try:
            self._work(progress)
        except Cancelled:
            self.cancelled = True
        except FaceMapError as e:
            self.error = str(e)
        except Exception as e:  # an unexpected fault: shown, not raised into Blender's event loop
            self.error = f"{type(e).__name__}: {e}"
        finally:
            type(self)._running.clear()

    def check_cancel(self) -> None:
        """In the job's thread: stop here (``Cancelled``) if the job has been cancelled."""
        if self._stop.is_set():
            raise Cancelled

    def start(self) -> None:
        self._thread = threading.Thread(target=self.run, name=self.thread_name, daemon=True)
        self._thread.start()

    def cancel(self, wait: bool = False) -> None:
        self._stop.set()
        if wait and self._thread is not None:
            self._thread.join()

    @property
    def done(self) -> bool:
        return self._thread is None or not self._thread.is_alive()


class JobOperator:
    """Mixin (before ``bpy.types.Operator``) for an operator whose work is a ``Job``: ``_prepare`` checks
    everything, sets ``self._job`` and ``self._obj_name`` (the object whose status shows progress) and returns
    whether to go on; ``_finish`` reports the ended job, in the main thread. It polls for a mesh object."""

    #: The words that start the status of a failed job ("Track", "Build Model").
    job_title = "FaceMap"
    if TYPE_CHECKING:  # set by ``_prepare``; ``report`` is bpy.types.Operator's
        _job: Job
        _obj_name: str

        def report(self, level: set[str], message: str) -> None: ...

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.object is not None and context.object.type == "MESH"

    def _prepare(self, context: bpy.types.Context) -> bool:
        raise NotImplementedError

    def _fail(self, s: Any, msg: str, level: str = "ERROR") -> bool:
        """Show ``msg`` in the object's status (``s``, its settings) and Blender's report; False, for ``_prepare``."""
        s.status = f"{self.job_title} failed: {msg}" if level == "ERROR" else msg
        self.report({level}, s.status)
        return False

    def _finish(self, context: bpy.types.Context) -> set[str]:
        raise NotImplementedError

    # ------------------------------------------------------------------ synchronous (scripts, background mode)

    def execute(self, context: bpy.types.Context) -> set[str]:
        if not self._prepare(context):
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, STEPS)
        try:
            self._job.run(progress=lambda f: wm.progress_update(int(STEPS * f)))
        finally:
            wm.progress_end()
        return self._finish(context)

    # ------------------------------------------------------------------ modal (the panel's button)

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if bpy.app.background or context.window is None:
            return self.execute(context)
        if not self._prepare(context):
            return {"CANCELLED"}
        wm = context.window_manager
        self._job.start()
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0, STEPS)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _stop_modal(self, context: bpy.types.Context) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if event.type == "ESC" and event.value == "PRESS":
            self._job.cancel()
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}  # the rest of Blender stays usable while the thread works
        job = self._job
        context.window_manager.progress_update(int(STEPS * job.fraction))
        obj = bpy.data.objects.get(self._obj_name)
        if obj is not None:
            obj.facemap.status = job.describe()
        for area in context.screen.areas if context.screen else ():
            if area.type == "VIEW_3D":
                area.tag_redraw()
        if not job.done:
            return {"RUNNING_MODAL"}
        self._stop_modal(context)
        return self._finish(context)

    def cancel(self, context: bpy.types.Context) -> None:
        """Blender ends the operator (a file is loaded, the window closes): stop the job, which writes nothing."""
        self._job.cancel(wait=True)
        self._stop_modal(context)
