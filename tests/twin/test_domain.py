"""Domain randomisation: one config of ranges, seeded draws, file overrides that fail loudly."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from twin.bullet import BulletClient, pybullet
from twin.domain import (
    TEXTURES,
    Domain,
    DomainConfig,
    apply_table_appearance,
    domain_config_from_dict,
    load_domain_config,
    sample_domain,
    table_texture_image,
)


def test_same_seed_same_domain_and_draws_stay_in_their_ranges():
    config = DomainConfig()
    a, b, c = sample_domain(config, 3), sample_domain(config, 3), sample_domain(config, 4)
    assert a == b and a != c
    draws = [sample_domain(config, seed) for seed in range(50)]
    for d in draws:
        assert len(d.object_rgbs) == config.max_objects
        assert all(config.object_size_scale[0] <= s <= config.object_size_scale[1] for s in d.object_size_scales)
        assert config.light_ambient[0] <= d.light_ambient <= config.light_ambient[1]
        assert config.audio_snr_db[0] <= d.audio_snr_db <= config.audio_snr_db[1]
        assert np.linalg.norm(d.light_direction) == pytest.approx(1.0)
        elevation = np.degrees(np.arcsin(d.light_direction[2]))
        assert config.light_elevation_deg[0] - 1e-9 <= elevation <= config.light_elevation_deg[1] + 1e-9
        assert np.all(np.abs(d.camera_offset_m) <= config.camera_position_jitter_mm / 1000)
        assert np.all(np.abs(d.camera_rotation_deg) <= config.camera_angle_jitter_deg)
        assert d.table_texture in config.table_textures
    assert len({d.table_texture for d in draws}) == len(TEXTURES)  # every kind gets drawn


def test_a_domain_survives_json_and_feeds_the_scene_per_object():
    domain = sample_domain(DomainConfig(max_objects=3), 0)
    again = Domain.from_dict(json.loads(json.dumps(domain.to_dict())))
    assert again == domain
    assert domain.object_rgb(4, (0, 0, 0)) == domain.object_rgbs[1]  # wraps around
    assert Domain().object_rgb(0, (0.1, 0.2, 0.3)) == (0.1, 0.2, 0.3)  # nominal: the scene's own colour
    assert Domain().object_scales(5) == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="colour_of_sky"):
        Domain.from_dict({"colour_of_sky": 1})


def test_a_fixed_range_fixes_the_value():
    config = domain_config_from_dict(
        {
            "audio_snr_db": [20, 20],
            "table_textures": ["checker"],
            "camera_position_jitter_mm": 0,
            "light_elevation_deg": [90, 90],
        }
    )
    for seed in range(5):
        d = sample_domain(config, seed)
        assert d.audio_snr_db == 20.0 and d.table_texture == "checker" and d.camera_offset_m == (0.0, 0.0, 0.0)
        assert d.light_direction == pytest.approx((0.0, 0.0, 1.0))


@pytest.mark.parametrize("suffix", [".json", ".toml"])
def test_a_file_overrides_fields_and_keeps_the_rest(tmp_path, suffix):
    path = tmp_path / f"test_domain{suffix}"
    if suffix == ".json":
        path.write_text(json.dumps({"audio_snr_db": [0, 5], "table_texture_tiles": [2, 3], "max_objects": 4}))
    else:
        path.write_text("audio_snr_db = [0, 5]\ntable_texture_tiles = [2, 3]\nmax_objects = 4\n")
    config = load_domain_config(path)
    assert config.audio_snr_db == (0.0, 5.0) and config.table_texture_tiles == (2, 3) and config.max_objects == 4
    assert config.light_ambient == DomainConfig().light_ambient
    d = sample_domain(config, 1)
    assert 0 <= d.audio_snr_db <= 5 and len(d.object_rgbs) == 4 and d.table_texture_tiles in (2, 3)


@pytest.mark.parametrize(
    "content, message",
    [
        ({"audio_snr": [0, 5], "light_colour": 1}, r"unknown field\(s\) \['audio_snr', 'light_colour'\]"),
        ({"light_ambient": [0.8, 0.2]}, "'light_ambient' has lo > hi"),
        ({"light_ambient": 0.5}, "'light_ambient' must be a range"),
        ({"table_texture_tiles": [2.5, 4]}, "'table_texture_tiles' must hold integers"),
        ({"table_textures": ["marble"]}, "'table_textures' must be a non-empty list"),
        ({"object_saturation": [0.5, 1.5]}, r"'object_saturation' must lie in \[0.0, 1.0\]"),
        ({"camera_angle_jitter_deg": "big"}, "'camera_angle_jitter_deg' must be a number"),
    ],
)
def test_bad_overrides_name_the_field_and_the_file(tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(ValueError, match=message) as error:
        load_domain_config(path)
    assert str(path) in str(error.value)


def test_unreadable_or_malformed_files_are_named(tmp_path):
    with pytest.raises(ValueError, match="cannot read domain config .*missing.json"):
        load_domain_config(tmp_path / "missing.json")
    broken = tmp_path / "broken.toml"
    broken.write_text("audio_snr_db = [0, \n")
    with pytest.raises(ValueError, match="broken.toml is not valid toml"):
        load_domain_config(broken)
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    with pytest.raises(ValueError, match="list.json must be a mapping"):
        load_domain_config(listed)


def test_table_textures_have_the_domain_colour_and_pattern():
    base = Domain(table_rgb=(0.5, 0.4, 0.3), table_texture_contrast=0.2, table_texture_tiles=4)
    plain = table_texture_image(dataclasses.replace(base, table_texture="plain", table_texture_contrast=0.0), 64, 64)
    assert np.all(plain == np.round(np.array([0.5, 0.4, 0.3]) * 255).astype(np.uint8))
    checker = table_texture_image(dataclasses.replace(base, table_texture="checker"), 64, 64).astype(float)
    assert np.allclose(checker[0, 0] / checker[0, 16], 1.2 / 0.8, rtol=0.02)  # squares of 16 px alternate
    noise = [
        table_texture_image(dataclasses.replace(base, table_texture="noise", table_texture_seed=s), 64, 64)
        for s in (0, 0, 1)
    ]
    assert np.array_equal(noise[0], noise[1]) and not np.array_equal(noise[0], noise[2])
    assert noise[0].std() > 2
    wide = table_texture_image(dataclasses.replace(base, table_texture="checker"), 96, 48)
    assert wide.shape == (48, 96, 3) and not np.array_equal(wide[0, 0], wide[0, 24])  # 4 squares of 24 px across


def test_the_table_appearance_reaches_the_renderer():
    client = BulletClient(pybullet.DIRECT)
    try:
        half = [0.5, 0.5, 0.01]
        visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=[1, 1, 1, 1])
        table = client.createMultiBody(0, client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half), visual)
        view = pybullet.computeViewMatrix([0, 0, 1], [0, 0, 0], [1, 0, 0])
        projection = pybullet.computeProjectionMatrixFOV(40, 1, 0.1, 3)

        def look() -> np.ndarray:
            rgb = client.getCameraImage(
                48,
                48,
                view,
                projection,
                renderer=pybullet.ER_TINY_RENDERER,
                lightDirection=[0, 0, 1],
                lightAmbientCoeff=0.5,
                lightDiffuseCoeff=0.3,
                lightSpecularCoeff=0.0,
            )[2]
            return np.asarray(rgb, dtype=float).reshape(48, 48, 4)[..., :3]

        assert apply_table_appearance(client, table, Domain(table_rgb=(0.8, 0.1, 0.1))) is None
        red = look()
        assert red[..., 0].mean() > 3 * red[..., 1].mean()
        sheet = apply_table_appearance(
            client,
            table,
            Domain(
                table_rgb=(0.1, 0.1, 0.8), table_texture="checker", table_texture_contrast=0.5, table_texture_tiles=2
            ),
        )
        checker = look()
        assert checker[..., 2].mean() > 3 * checker[..., 0].mean()
        bright, dark = checker[12, 12, 2], checker[12, 36, 2]  # two neighbouring squares of the 2x2 board
        assert bright > 1.5 * dark or dark > 1.5 * bright
        assert client.getAABB(sheet)[0][2] > 0.01  # the sheet lies on the top face ...
        assert client.getCollisionShapeData(sheet, -1) == ()  # ... and is invisible to physics
    finally:
        client.disconnect()
