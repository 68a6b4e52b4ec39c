"""Rendering: true projection vs rendered pixels, appearance for perception (few renders)."""

import numpy as np
import pytest

from sim.world import open_world


@pytest.fixture(scope="module")
def world():
    w = open_world("tasks/cylinder.yaml", seed=1, trial=1)
    yield w
    w.close()


def test_true_projection_lands_on_the_rendered_marker_centroid(world):
    _check_marker(world)


def test_true_projection_at_another_resolution_and_aspect():
    w = open_world("tasks/square.yaml", seed=2, trial=3, image_size=(360, 200))
    _check_marker(w)
    w.close()


def _check_marker(world):
    p = world.truth().hole_point + np.array([0.05, 0.06, 0.04])
    world.set_marker(p)
    for side in ("left", "right"):
        mask = world.segmentation(side)["marker"]
        assert mask.sum() > 8
        vs, us = np.nonzero(mask)
        centroid = np.array([us.mean(), vs.mean()])
        uv = world.project(side, p)
        assert np.linalg.norm(centroid - uv) < 1.0, (side, centroid, uv)
    world.set_marker(None)
    assert not world.segmentation("left")["marker"].any()


def test_appearance_peg_green_fixture_red_opening_dark(world):
    left, right = world.capture()
    assert left.shape == (480, 640, 3) and left.dtype == np.uint8
    seg = world.segmentation("left")
    img = left.astype(int)
    peg = img[seg["peg"]]
    red = img[seg["hole"]]
    assert seg["peg"].sum() > 300 and seg["hole"].sum() > 1000
    assert (peg[:, 1] > peg[:, 0] + 40).mean() > 0.95  # green
    assert (red[:, 0] > red[:, 1] + 60).mean() > 0.95  # red
    # looking into the hole (its centre on the rim plane): dark, not red
    u, v = np.round(world.project("left", world.truth().hole_point)).astype(int)
    r, g, b = img[v, u]
    assert max(r, g, b) < 90 and abs(r - g) < 25
    # the robot, gripper and table are neutral (no strong red or green hue)
    rest = img[~(seg["peg"] | seg["fixture"])]
    chroma = rest.max(axis=1) - rest.min(axis=1)
    assert np.percentile(chroma, 99) < 30


def test_supersampled_segmentation_is_the_same_view_at_finer_pixels(world):
    one = world.segmentation("left")
    four = world.segmentation("left", supersample=4)
    assert four["peg"].shape == (4 * 480, 4 * 640)
    for name in ("peg", "hole"):
        cover = four[name].reshape(480, 4, 640, 4).mean(axis=(1, 3))  # coverage per pixel
        both = (cover > 0.5) & one[name]
        union = (cover > 0.5) | one[name]
        assert both.sum() / union.sum() > 0.97, name
        assert abs(cover.sum() - one[name].sum()) < 0.02 * one[name].sum(), name
        # the marker convention: fine pixel (i, j) sits at ((i + 0.5) / 4 - 0.5, ...) [px]
        vs, us = np.nonzero(four[name])
        vs1, us1 = np.nonzero(one[name])
        c4 = np.array([(us + 0.5).mean() / 4 - 0.5, (vs + 0.5).mean() / 4 - 0.5])
        assert np.hypot(*(c4 - [us1.mean(), vs1.mean()])) < 0.3, name
    with pytest.raises(ValueError, match="supersample"):
        world.segmentation("left", supersample=0)


def test_an_image_sized_framebuffer_renders_the_pixels_of_the_model_sized_one():
    """The cameras render into a framebuffer of exactly the image size (cheaper); the image is
    the one MuJoCo renders into the model's larger (800x600) offscreen buffer, pixel for
    pixel, with the scene's 4x multisampling, at two sizes."""
    import mujoco

    for size in ((320, 240), (640, 480)):
        w = open_world("tasks/cylinder.yaml", seed=3, trial=2, image_size=size)
        try:
            vis = w.model.vis.global_
            assert (vis.offwidth, vis.offheight) == (800, 600)
            assert w.model.vis.quality.offsamples == 4
            ours = w.cameras.render("left")
            ctx = w.cameras._renderers["rgb"]._mjr_context
            assert (ctx.offWidth, ctx.offHeight) == size
            r = mujoco.Renderer(w.model, height=size[1], width=size[0])
            try:
                r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
                r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
                r.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
                r.update_scene(w.data, camera="left", scene_option=w.cameras._vopt)
                big = r.render()
            finally:
                r.close()
            assert ours.shape == (size[1], size[0], 3)
            assert (ours > 0).any()
            np.testing.assert_array_equal(ours, big)
        finally:
            w.close()


@pytest.mark.parametrize("box", [(200, 96, 520, 336), (0, 0, 136, 96), (504, 400, 640, 480)])
def test_a_region_render_is_the_whole_render_inside_and_0_outside(world, box):
    """The frustum narrowed to the box: the box's pixels of the whole image, up to the
    projection's rounding (a few pixels one level apart), nothing outside."""
    x0, y0, x1, y1 = box
    for side in ("left", "right"):
        whole = world.render(side)
        part = world.cameras.render_region(side, box)
        assert part.shape == whole.shape and part.dtype == whole.dtype
        d = np.abs(part[y0:y1, x0:x1].astype(int) - whole[y0:y1, x0:x1].astype(int))
        assert (d.max(axis=2) > 0).mean() < 1e-3
        outside = part.copy()
        outside[y0:y1, x0:x1] = 0
        assert not outside.any()
    left, right = world.capture_regions({"left": box, "right": None})
    assert np.array_equal(right, world.render("right"))
    assert not left[: box[1]].any() and left[box[1] : box[3], box[0] : box[2]].any()
    with pytest.raises(ValueError, match="not inside"):
        world.cameras.render_region("left", (600, 0, 700, 10))
