import pytest

from llmnav_local.scene import load_scene

SCENES = ("living_room", "kitchen", "bedroom")


@pytest.fixture(scope="session", params=SCENES)
def any_scene(request):
    return load_scene(request.param)
