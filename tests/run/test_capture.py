"""The loop's frame stream: region read-outs when the camera offers them, whole frames else."""

import numpy as np

from qpservo.run.capture import FrameStream

BOX = (8, 16, 40, 48)


class Camera:
    image_size = (64, 48)

    def __init__(self):
        self.calls: list = []

    def capture(self):
        self.calls.append("whole")
        img = np.full((48, 64, 3), 7, np.uint8)
        return img, img.copy()

    def capture_regions(self, regions):
        self.calls.append(dict(regions))
        left, right = self.capture()
        self.calls.pop()
        for img, side in ((left, "left"), (right, "right")):
            box = regions.get(side)
            if box is not None:
                x0, y0, x1, y1 = box
                keep = img[y0:y1, x0:x1].copy()
                img[:] = 0
                img[y0:y1, x0:x1] = keep
        return left, right


def test_regions_are_read_out_counted_and_the_last_frame_refreshed_whole():
    cam = Camera()
    fs = FrameStream(cam, [])
    first = fs.capture()
    assert cam.calls == ["whole"] and first["left"].all()
    pair = fs.next(True, {"left": BOX, "right": None})
    assert cam.calls[-1] == {"left": BOX, "right": None}
    assert not pair["left"][0].any() and pair["right"].all()
    assert fs.region_views == 1 and fs.region_fraction == [32 * 32 / (64 * 48)]
    fs.refresh_at_end()  # the pictures get the scene whole
    assert cam.calls[-1] == "whole" and fs.last["left"].all()


def test_whole_frames_without_regions_without_the_capability_or_with_every_frame():
    cam = Camera()
    fs = FrameStream(cam, [])
    fs.next(True, None)
    fs.next(True, {"left": None, "right": None})
    assert cam.calls == ["whole", "whole"]
    fs = FrameStream(cam, [], every_frame=True)  # injected faults wrap ``capture``
    fs.next(True, {"left": BOX, "right": BOX})
    assert cam.calls[-1] == "whole" and fs.region_views == 0

    class Plain:  # a camera with no region read-out
        image_size = (64, 48)

        def capture(self):
            img = np.ones((48, 64, 3), np.uint8)
            return img, img

    fs = FrameStream(Plain(), [])
    pair = fs.next(True, {"left": BOX, "right": BOX})
    assert pair["left"].all() and fs.region_views == 0
    fs.refresh_at_end()  # nothing partial, nothing stale: no capture needed
    assert not fs._stale and not fs._partial


def test_an_unread_tick_reads_no_region():
    cam = Camera()
    fs = FrameStream(cam, [])
    fs.capture()
    fs.next(False, {"left": BOX, "right": BOX})
    assert cam.calls == ["whole"] and fs.skipped == 1
