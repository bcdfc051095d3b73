import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from deepflight.sim.forest import scripted_forest  # noqa: E402
from deepflight.sim.topdown import draw_topdown  # noqa: E402


def test_reward_zones_are_drawn_as_rings_of_the_safe_distance_around_each_surface():
    forest = scripted_forest([(3.0, 1.0, 0.5), (5.0, -2.0, 0.5), (90.0, 90.0, 0.5)], 6.0)
    path = [(0.0, 0.0), (6.0, 0.0)]
    fig, (plain, zoned) = plt.subplots(1, 2)
    draw_topdown(plain, forest, [path])
    draw_topdown(zoned, forest, [path], zone_m=2.0)
    radii = sorted(p.radius for p in zoned.patches if isinstance(p, Circle))
    assert sorted(p.radius for p in plain.patches) == [0.5, 0.5]  # the far cylinder is not drawn
    assert radii == [0.5, 0.5, 2.5, 2.5]
    assert [t.get_text() for t in zoned.legend().get_texts()] == ["reward zone (2 m)"]
    plt.close(fig)
