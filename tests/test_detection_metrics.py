"""Detection metrics on hand-made boxes whose answers are worked out by hand."""

import math

import numpy as np
import pytest

from aircatch.perception.detection_metrics import (average_precision, evaluate_detections,
                                                   iou_matrix, match_image)


def test_iou_of_known_overlaps():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30], [0, 0, 5, 5]])
    iou = iou_matrix(a, b)
    # identical; half overlap: 50 / 150; disjoint; contained quarter: 25 / 100
    np.testing.assert_allclose(iou, [[1.0, 1 / 3, 0.0, 0.25]])
    assert iou_matrix(np.zeros((0, 4)), b).shape == (0, 4)


def test_iou_rejects_bad_shapes():
    with pytest.raises(ValueError):
        iou_matrix(np.zeros((2, 3)), np.zeros((1, 4)))


def test_match_takes_highest_score_first_and_each_gt_once():
    gt = np.array([[0, 0, 10, 10]])
    pred = np.array([[0, 0, 10, 10], [1, 0, 11, 10]])
    # the second box scores higher: it gets the ground truth, the exact one becomes a duplicate
    m = match_image(pred, np.array([0.5, 0.9]), gt)
    assert m.tolist() == [-1, 0]


def test_match_needs_the_iou_threshold():
    gt = np.array([[0, 0, 10, 10]])
    pred = np.array([[5, 0, 15, 10]])  # IoU 1/3
    assert match_image(pred, [0.9], gt, 0.5).tolist() == [-1]
    assert match_image(pred, [0.9], gt, 0.3).tolist() == [0]


def test_average_precision_perfect_and_worst():
    assert average_precision(np.array([True, True]), np.array([0.9, 0.8]), 2) == pytest.approx(1.0)
    assert average_precision(np.array([False, False]), np.array([0.9, 0.8]), 2) == 0.0
    assert average_precision(np.zeros(0, bool), np.zeros(0), 3) == 0.0
    assert math.isnan(average_precision(np.zeros(0, bool), np.zeros(0), 0))


def test_average_precision_all_points_interpolation_by_hand():
    # Ranking: TP, FP, TP with 2 ground truths.
    # recall 0.5 at precision 1, then recall 1.0 at precision 2/3 -> AP = 0.5*1 + 0.5*2/3
    ap = average_precision(np.array([True, False, True]), np.array([0.9, 0.8, 0.7]), 2)
    assert ap == pytest.approx(0.5 + 0.5 * 2 / 3)
    # FP first: precision envelope at recall 0.5 is 1/2, at 1.0 it is 2/3 -> interpolated
    # precision is max over higher recall = 2/3 for both steps -> AP = 2/3
    ap = average_precision(np.array([False, True, True]), np.array([0.9, 0.8, 0.7]), 2)
    assert ap == pytest.approx(2 / 3)
    # a missed ground truth caps AP at the recall reached
    ap = average_precision(np.array([True]), np.array([0.9]), 2)
    assert ap == pytest.approx(0.5)


def test_evaluate_detections_over_images():
    images = [
        # image 1: one good detection (centre off by 1 px in x) and one low-score false positive
        (np.array([[1, 0, 11, 10], [50, 50, 60, 60]]), np.array([0.9, 0.2]),
         np.array([[0, 0, 10, 10]])),
        # image 2: the drone is missed, a false positive scores high
        (np.array([[100, 100, 120, 120]]), np.array([0.8]), np.array([[0, 0, 20, 20]])),
        # image 3: nothing to find, nothing found
        (np.zeros((0, 4)), np.zeros(0), np.zeros((0, 4))),
    ]
    m = evaluate_detections(images, iou_threshold=0.5, score_threshold=0.5)
    assert m.n_images == 3 and m.n_gt == 2
    assert m.n_pred == 2 and m.n_tp == 1
    assert m.precision == pytest.approx(0.5)
    assert m.recall == pytest.approx(0.5)
    assert m.median_centre_error_px == pytest.approx(1.0)
    # ranking: 0.9 TP, 0.8 FP, 0.2 FP; 2 gt -> AP = 0.5 * 1
    assert m.ap == pytest.approx(0.5)
    d = m.as_dict()
    assert d["ap"] == pytest.approx(0.5)


def test_evaluate_detections_undefined_values_are_nan_and_none_in_json():
    m = evaluate_detections([(np.zeros((0, 4)), np.zeros(0), np.zeros((0, 4)))])
    assert math.isnan(m.precision) and math.isnan(m.recall) and math.isnan(m.ap)
    assert m.as_dict()["ap"] is None


def test_a_prediction_takes_a_counted_box_before_an_ignored_one():
    gt = np.array([[0, 0, 10, 10], [1, 0, 11, 10]])
    pred = np.array([[0, 0, 10, 10]])  # IoU 1 with the first box, 9/11 with the second
    assert match_image(pred, [0.9], gt, 0.5).tolist() == [0]
    assert match_image(pred, [0.9], gt, 0.5, gt_ignore=np.array([True, False])).tolist() == [1]
    # With the counted box taken, a second prediction may still fall on the ignored one.
    assert match_image(np.array([[0, 0, 10, 10], [1, 0, 11, 10]]), [0.9, 0.8], gt, 0.5,
                       gt_ignore=np.array([True, False])).tolist() == [1, 0]
    with pytest.raises(ValueError):
        match_image(pred, [0.9], gt, 0.5, gt_ignore=np.array([True]))


def test_boxes_outside_the_size_range_are_neither_required_nor_penalised():
    images = [
        # a 40 px drone found, an 8 px drone found, an 8 px false positive, a 30 px false positive
        (np.array([[0, 0, 40, 30], [100, 100, 108, 106], [200, 200, 208, 208], [300, 300, 330, 320]]),
         np.array([0.9, 0.8, 0.7, 0.6]),
         np.array([[0, 0, 40, 30], [100, 100, 108, 106]])),
        # a missed 10 px drone and a missed 20 px one
        (np.zeros((0, 4)), np.zeros(0), np.array([[0, 0, 10, 10], [50, 50, 70, 60]])),
    ]
    every = evaluate_detections(images, score_threshold=0.5)
    # 4 ground truths; ranking TP TP FP FP -> AP = 0.5
    assert (every.n_gt, every.n_pred, every.n_tp) == (4, 4, 2)
    assert every.ap == pytest.approx(0.5)
    big = evaluate_detections(images, score_threshold=0.5, size_range=(16.0, math.inf))
    # The 8 and 10 px drones do not count; the 8 px false positive is ignored, the 30 px one is
    # not: ranking TP FP over 2 ground truths -> AP = 0.5, precision 1/2, recall 1/2.
    assert (big.n_gt, big.n_pred, big.n_tp) == (2, 2, 1)
    assert big.ap == pytest.approx(0.5)
    assert big.precision == pytest.approx(0.5) and big.recall == pytest.approx(0.5)
    small = evaluate_detections(images, score_threshold=0.5, size_range=(0.0, 16.0))
    # The 8 and 10 px drones count, the 8 px false positive too; the 40 px TP and the 30 px
    # false positive are ignored: ranking TP FP over 2 -> AP = 0.5.
    assert (small.n_gt, small.n_pred, small.n_tp) == (2, 2, 1)
    assert small.ap == pytest.approx(0.5)
