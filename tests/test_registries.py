"""One rule for every registry (``grimgep.imgep.config.REGISTRY_RULE``): a built-in name is refused;
one of yours registered again replaces the earlier entry. Samplers, embedders and experiments alike."""

import pytest

from grimgep.grim import clustering
from grimgep.grim.config import EMBEDDER_NAMES
from grimgep.imgep import samplers
from grimgep.imgep.config import BUILTIN_SAMPLERS, REGISTRY_RULE, SAMPLER_LABELS
from grimgep.suite import experiments


def _sampler(tag):
    def factory(cfg, space):
        return samplers.OnlineRIG(cfg, space)

    factory.tag = tag
    return factory


def _embedder(tag):
    def factory(cfg, capacity, image_shape, device, seed):
        raise NotImplementedError

    factory.tag = tag
    return factory


def _experiment(name, tag):
    return experiments.Experiment(
        name, f"registry test {tag}", experiments.playground_smoke, (experiments.Method("onlinerig"),), 1
    )


REGISTRIES = {
    # name: (register(name, tag), the registered entry's tag, a built-in name, the table, cleanup)
    "sampler": (
        lambda n, t: samplers.register_sampler(n, _sampler(t)),
        lambda n: getattr(samplers.SAMPLERS[n].factory, "tag", None),
        "countbased",
        lambda n: samplers.SAMPLERS.pop(n, None),
    ),
    "embedder": (
        lambda n, t: clustering.register_embedder(n, _embedder(t)),
        lambda n: getattr(clustering.EMBEDDERS[n], "tag", None),
        "pretrained",
        lambda n: (clustering.EMBEDDERS.pop(n, None), n in EMBEDDER_NAMES and EMBEDDER_NAMES.remove(n)),
    ),
    "experiment": (
        lambda n, t: experiments.register_experiment(_experiment(n, t)),
        lambda n: experiments.EXPERIMENTS[n].description,
        "perf-3d",
        lambda n: experiments.EXPERIMENTS.pop(n, None),
    ),
}


@pytest.mark.parametrize("kind", sorted(REGISTRIES))
def test_every_registry_refuses_built_in_names_and_replaces_yours(kind):
    register, tag_of, builtin, cleanup = REGISTRIES[kind]
    name = f"registry-rule-{kind}"
    try:
        register(name, "first")
        register(name, "second")  # again: replaced, not refused
        assert tag_of(name) in ("second", "registry test second")
        with pytest.raises(ValueError, match="built-in"):
            register(builtin, "third")
        assert tag_of(builtin) not in ("third", "registry test third")
    finally:
        cleanup(name)
    if kind == "embedder":
        register(name, "x")
        register(name, "y")
        assert EMBEDDER_NAMES.count(name) == 1  # the names the CLI lists, once each
        cleanup(name)


def test_one_table_of_sampler_names():
    assert tuple(SAMPLER_LABELS) == BUILTIN_SAMPLERS
    assert set(BUILTIN_SAMPLERS) <= set(samplers.SAMPLERS)
    assert experiments.SAMPLER_NAMES is SAMPLER_LABELS
    assert "replaces" in REGISTRY_RULE and "refused" in REGISTRY_RULE
