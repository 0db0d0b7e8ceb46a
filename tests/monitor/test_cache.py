import numpy as np

from monitor.cache import FeatureCache, episode_features
from monitor.features import FeatureConfig
from monitor.recordings import load_records

CFG = FeatureConfig(image_size=16, audio_windows=64)


def test_cache_returns_what_decoding_gives(tmp_path, native_dir):
    rec = load_records(native_dir).records[5]
    cache = FeatureCache(tmp_path / "cache", CFG)
    first, again = cache.features(rec), cache.features(rec)
    direct = episode_features(rec, CFG)
    np.testing.assert_allclose(np.asarray(again.frames, np.float32), direct.frames, atol=2e-3)  # float16 storage
    np.testing.assert_array_equal(first.mfcc, direct.mfcc)
    assert again.phases == direct.phases and np.array_equal(again.mean_depth, direct.mean_depth)
