"""model.edge_context: boxes that touch the image border are grown beyond it before the crop, the same
way in training items, evaluation and prediction; the answer keeps the box as given."""

import numpy as np
import pytest

from bike8d.geometry.crop import edge_context_box
from bike8d.predictor import Predictor
from tests.photos.test_cameras import _image, _model


def test_edge_context_box_known_values():
    W, H = 200.0, 150.0
    boxes = np.array([[0.0, 30.0, 60.0, 120.0],  # left and bottom edges (30 + 120 = 150)
                      [40.0, 30.0, 100.0, 90.0],  # inside
                      [120.0, 0.3, 80.0, 40.0]])  # top (within half a pixel) and right (120 + 80 = 200)
    got = edge_context_box(boxes, W, H, 0.25)
    np.testing.assert_allclose(got[0], [-30.0, 30.0, 90.0, 150.0])  # 0.25 x 120 on the left and the bottom
    np.testing.assert_allclose(got[1], boxes[1])
    np.testing.assert_allclose(got[2], [120.0, 0.3 - 20.0, 100.0, 60.0])  # 0.25 x 80 on the top and the right
    np.testing.assert_allclose(edge_context_box(boxes, W, H, 0.0), boxes)
    np.testing.assert_allclose(edge_context_box(boxes[0], W, H, 0.25), got[0])  # one box alone


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    kw = dict(camera_aware=True, fit_pose=False, fit_articulation=[])
    return _model(tmp_path_factory, **kw), _model(tmp_path_factory, edge_context=0.25, **kw)


def test_predictor_crops_the_grown_box_and_answers_with_the_given_one(models):
    plain, grown = (Predictor.from_checkpoint(m) for m in models)
    img = _image()
    inside, cut = [40.0, 30.0, 100.0, 90.0], [0.0, 30.0, 80.0, 90.0]
    K = np.array([[220.0, 0, 100], [0, 220, 75], [0, 0, 1]])
    a_in, a_cut = plain.predict(img, [inside, cut], K)
    b_in, b_cut = grown.predict(img, [inside, cut], K)
    assert a_cut["bbox"] == b_cut["bbox"] == cut and b_in["bbox"] == inside
    # a box inside the image: the same crop, the same answer (the two networks share their weights)
    np.testing.assert_allclose(b_in["keypoints_2d"], a_in["keypoints_2d"], atol=1e-6)
    np.testing.assert_allclose([b_in["pose8d"][k] for k in b_in["pose8d"]],
                               [a_in["pose8d"][k] for k in a_in["pose8d"]], atol=1e-4)
    # a box at the border: the answer is the plain network's for the grown box, but for the box it names
    [c_cut] = plain.predict(img, [edge_context_box(np.array(cut), 200, 150, 0.25)], K)
    np.testing.assert_allclose(b_cut["keypoints_2d"], c_cut["keypoints_2d"], atol=1e-6)
    np.testing.assert_allclose([b_cut["pose8d"][k] for k in b_cut["pose8d"]],
                               [c_cut["pose8d"][k] for k in c_cut["pose8d"]], atol=1e-4)  # batch of 2 vs 1
    assert c_cut["bbox"] != cut
    assert not np.allclose(b_cut["keypoints_2d"], a_cut["keypoints_2d"], atol=1e-3)


def test_edge_context_out_of_range_is_refused():
    import torch

    from bike8d.errors import Bike8dError
    from bike8d.model.config import NetworkConfig
    from bike8d.model.network import build_network
    from tests.model.toydata import BASE_KEYPOINTS

    with pytest.raises(Bike8dError, match="model.edge_context"):
        build_network(NetworkConfig(edge_context=-0.1), torch.tensor(BASE_KEYPOINTS, dtype=torch.float32))
