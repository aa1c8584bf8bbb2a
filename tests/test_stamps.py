"""_stamps: a cached result is valid only for the very tensor it was made from, unchanged."""
import torch

from torchmanifold._stamps import cacheable, stamp, unchanged


def test_a_stamp_sees_in_place_changes_and_other_tensors():
    t = torch.arange(6.0).reshape(2, 3)
    kept = stamp(t)
    assert unchanged(t, kept)
    assert not unchanged(t.clone(), kept)              # equal values, another tensor
    assert not unchanged(t.reshape(3, 2), kept)         # the same storage, another shape
    t.add_(1.0)
    assert not unchanged(t, kept)
    assert unchanged(None, None) and not unchanged(t, None) and not unchanged(None, kept)


def test_inference_tensors_are_not_cacheable():
    with torch.inference_mode():
        t = torch.ones(3)
    assert not cacheable(t) and cacheable(torch.ones(3), None)
