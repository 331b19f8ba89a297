import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.perception.letterbox import crop_around, letterbox


@settings(max_examples=30, deadline=None)
@given(
    w=st.integers(20, 900), h=st.integers(20, 600),
    x1=st.floats(0, 0.8), y1=st.floats(0, 0.8), bw=st.floats(0.01, 0.2), bh=st.floats(0.01, 0.2),
)
def test_box_round_trip_is_identity(w, h, x1, y1, bw, bh):
    img = np.zeros((h, w, 3), np.uint8)
    _, tf = letterbox(img, (320, 192))
    box = np.array([[x1 * w, y1 * h, (x1 + bw) * w, (y1 + bh) * h]])
    np.testing.assert_allclose(tf.boxes_to_original(tf.boxes_to_input(box)), box, atol=1e-9)


def test_letterbox_keeps_aspect_and_places_content_where_mapping_says():
    img = np.zeros((240, 424, 3), np.uint8)
    img[100:110, 200:210] = 255  # a white square at x 200-210, y 100-110
    out, tf = letterbox(img, (256, 256))
    assert out.shape == (256, 256, 3)
    assert abs(tf.scale_x - tf.scale_y) < 0.01  # aspect preserved
    assert out[0, 0, 0] == 114  # padding band
    bx = tf.boxes_to_input(np.array([[200, 100, 210, 110]]))[0]
    ys, xs = np.nonzero(out[:, :, 0] > 200)
    np.testing.assert_allclose([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], bx, atol=1.5)


def test_crop_maps_back_to_image_pixels():
    img = np.zeros((100, 100, 3), np.uint8)
    img[5:9, 3:7] = 255
    crop, tf = crop_around(img, (2.0, 2.0), 32)  # crop hangs over the image corner
    ys, xs = np.nonzero(crop[:, :, 0] == 255)
    box_crop = np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], float)
    np.testing.assert_allclose(tf.boxes_to_original(box_crop), [[3, 5, 7, 9]])


def test_rectangular_crop_pads_outside_and_maps_back():
    from pipeline.perception.letterbox import PAD_VALUE, crop_rect

    img = np.zeros((48, 80, 3), np.uint8)
    img[40:44, 70:76] = 255
    crop, tf = crop_rect(img, 64, 32, 24, 16)  # overhangs the right and bottom edges
    assert crop.shape == (16, 24, 3) and tf.input_size == (24, 16)
    assert crop[15, 23, 0] == PAD_VALUE and crop[0, 0, 0] == 0
    ys, xs = np.nonzero(crop[:, :, 0] == 255)
    box_crop = np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]], float)
    np.testing.assert_allclose(tf.boxes_to_original(box_crop), [[70, 40, 76, 44]])
