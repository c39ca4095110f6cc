"""The simulated camera: a region of the frame drawn alone is that region of the whole frame,
so the simulated rig may redraw only where the body is."""

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from inchworm_lab.camera.scene import SceneStyle, body_region, render
from inchworm_lab.experiment.rig import SceneOptions
from inchworm_lab.model.shape_fit import ShapeFitter


@settings(max_examples=15, deadline=None)
@given(st.floats(0.0, 0.7), st.floats(0.0, 0.7), st.floats(-10.0, 120.0),
       st.tuples(st.booleans(), st.booleans()), st.sampled_from(["640x480", "1280x720"]),
       st.sampled_from([1, 2, 4]))
def test_a_region_drawn_alone_is_that_region_of_the_frame(surrogate, al, ar, foot, leds,
                                                          size, ss):
    fitter = ShapeFitter(surrogate)
    assume(fitter.sur.shape.residual(al, ar, 0.0)[()] <= 0)  # feasible: a body to draw
    cam = SceneOptions(size=size).camera()
    style = SceneStyle(noise=0.0, ss=ss)
    full, truth = render(fitter, cam, style, al, ar, foot, leds, as_float=True)
    x0, y0, x1, y1 = body_region(fitter, cam, style, al, ar, foot)
    part, truth_r = render(fitter, cam, style, al, ar, foot, leds, as_float=True,
                           region=(x0, y0, x1, y1))
    np.testing.assert_array_equal(part, full[y0:y1, x0:x1])
    np.testing.assert_array_equal(truth_r, truth)
    # outside the region the frame is the empty scene, which the rig draws once
    empty, _ = render(fitter, cam, style, 0.0, 0.0, foot, as_float=True, body=False)
    outside = np.ones(full.shape, bool)
    outside[y0:y1, x0:x1] = False
    np.testing.assert_array_equal(full[outside], empty[outside])
    # and the region holds every marker whole
    inside = (truth[:, 0] >= x0 + 4) & (truth[:, 0] <= x1 - 4) & (truth[:, 1] >= y0 + 4) & \
        (truth[:, 1] <= y1 - 4)
    in_frame = (truth[:, 0] > 4) & (truth[:, 0] < cam.width - 4)
    assert np.all(inside | ~in_frame)
