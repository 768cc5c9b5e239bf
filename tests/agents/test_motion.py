"""The one minimum-jerk profile every scripted arm moves with."""

import numpy as np

from agents.motion import min_jerk


def test_min_jerk_starts_and_ends_at_rest_and_peaks_at_1_875():
    s = np.linspace(0.0, 1.0, 100001)
    b = min_jerk(s)
    assert b[0] == 0.0 and b[-1] == 1.0 and np.all(np.diff(b) >= 0)
    v = np.gradient(b, s)
    a = np.gradient(v, s)
    assert abs(v[0]) < 1e-6 and abs(v[-1]) < 1e-6 and abs(a[0]) < 1e-3 and abs(a[-1]) < 1e-3
    assert abs(v.max() - 1.875) < 1e-6 and abs(s[np.argmax(v)] - 0.5) < 1e-4
    np.testing.assert_allclose(b + b[::-1], 1.0, atol=1e-12)  # symmetric about the middle
    assert float(min_jerk(0.5)) == 0.5
