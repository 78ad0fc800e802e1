"""The one reporting mixin every SEMM operator goes through: a library error becomes one sentence, not a
traceback; and the poll of operators that need a rig."""

from __future__ import annotations

from semm_model.errors import SEMMError

from . import blender_data, material


class ReportingOperator:
    """Mixin for every SEMM operator: its work is `run(context, target)`, which may report warnings and returns
    nothing or the operator's result set. A library error (`SEMMError`) or a file error becomes one error
    report and CANCELLED, never a traceback. `target` is the active object unless a subclass says otherwise."""

    bl_options = {"REGISTER", "UNDO"}

    def target(self, context):
        return context.active_object

    def execute(self, context):
        try:
            return self.run(context, self.target(context)) or {"FINISHED"}
        except SEMMError as exc:
            self.report({"ERROR"}, str(exc))
        except OSError as exc:  # a folder that cannot be written, a disk that is full
            self.report({"ERROR"}, f"{exc.strerror or exc}: {exc.filename or ''}; check the path and its permissions")
        return {"CANCELLED"}

    def make_own(self, ob) -> list[str]:
        """`material.make_own`, each material it copied said in an info line; returns those lines."""
        notes = [f"{ob.name}: {note}" for note in material.make_own(ob)]
        for note in notes:
            self.report({"INFO"}, note)
        return notes


def needs_rig(cls, context) -> bool:
    """The poll of operators that work on a rig: false, with a message saying what to do, for anything else."""
    if blender_data.is_rig(context.active_object):
        return True
    cls.poll_message_set("select a face set up as a wrinkle rig (Setup Wrinkle Rig) first")
    return False
