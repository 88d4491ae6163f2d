"""eh_core.progress: the stages' progress protocol, with no reporter and with a recording one."""

from eh_core.progress import counter, reporting, track


class Recorder:
    def __init__(self):
        self.events = []

    def update(self, stage, done, total):
        self.events.append(("update", stage, done, total))

    def close(self, stage):
        self.events.append(("close", stage))


def test_without_a_reporter_items_pass_unchanged():
    assert list(track(iter([3, 1, 2]), "x")) == [3, 1, 2]
    with counter("y", 2) as steps:
        steps()
    assert steps.done == 1


def test_track_and_counter_report_every_step_and_close():
    rec = Recorder()
    with reporting(rec):
        assert list(track([10, 20], "features")) == [10, 20]
        with counter("mapping", 3) as registered:
            registered()
            registered.advance(2)
    assert rec.events == [("update", "features", 0, 2), ("update", "features", 1, 2), ("update", "features", 2, 2),
                          ("close", "features"), ("update", "mapping", 0, 3), ("update", "mapping", 1, 3),
                          ("update", "mapping", 3, 3), ("close", "mapping")]
    assert list(track([1], "after")) == [1] and rec.events[-1] == ("close", "mapping")  # reporter no longer open


def test_a_stage_that_raises_is_closed():
    rec = Recorder()
    with reporting(rec):
        try:
            for _ in track(range(5), "fit"):
                raise RuntimeError("boom")
        except RuntimeError:
            pass
    assert rec.events[-1] == ("close", "fit")
