"""BCPolicy and DAgger: learning beats chance, batched acting, save/load, bad input refused."""

import joblib
import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from dogsim.bc import BCPolicy, dagger
from dogsim.cli import main
from dogsim.demos import collect_demonstrations
from dogsim.env import HerdingConfig, HerdingSimulation
from dogsim.evaluate import evaluate
from dogsim.policies import load_policy
from dogsim.runner import run

#: a small task that a few demonstrations can teach: 6 sheep, the goal about 75 m from the flock
TASK = HerdingConfig(goal=(60.0, 60.0), max_steps=300)
SMALL = {"hidden_layer_sizes": (64, 64), "batch_size": 64}


@pytest.fixture(scope="module")
def demos():
    return collect_demonstrations(n_sheep=6, n_episodes=10, seed=0, config=TASK, max_steps=300)


@pytest.fixture(scope="module")
def policy(demos):
    return BCPolicy(max_iter=30, random_state=0, **SMALL).fit(demos)


class RandomDog:
    """A uniformly random action per episode and step (seeded)."""

    def __init__(self, seed):
        self.rng = np.random.default_rng(seed)

    def act(self, observations):
        return self.rng.integers(0, 8, size=observations.shape[0])


def test_a_policy_trained_on_a_few_demonstrations_imitates_the_expert_far_better_than_chance(policy):
    held_out = collect_demonstrations(n_sheep=6, n_episodes=5, seed=100, config=TASK, max_steps=300)
    agreement = policy.score(held_out.observations, held_out.actions)
    chance = (RandomDog(0).act(held_out.observations) == held_out.actions).mean()
    # the snapped expert's labels flip between neighbouring actions as it zigzags along a
    # direction between two of them, so even a perfect clone of its policy agrees far from 100 %
    assert chance < 0.2 and agreement > 3 * chance and agreement > 0.4


def test_plain_cloning_of_ten_demonstrations_herds_far_better_than_a_random_dog():
    demos = collect_demonstrations(n_sheep=6, n_episodes=10, seed=0, config=TASK, max_steps=300, encoding="relative")
    policy = BCPolicy(encoding="relative", max_iter=30, random_state=0, **SMALL).fit(demos)
    learned = run(policy, 6, n_episodes=20, seed=100, config=TASK)
    chance = run(RandomDog(1), 6, n_episodes=20, seed=100, config=TASK)
    assert learned.success.mean() >= chance.success.mean() + 0.5


def test_ten_demonstrations_and_a_little_dagger_herd_far_better_than_a_random_dog():
    demos = collect_demonstrations(n_sheep=6, n_episodes=10, seed=0, config=TASK, max_steps=300, encoding="relative")
    policy = BCPolicy(encoding="relative", max_iter=15, random_state=0, **SMALL)
    dagger(policy, demos, rounds=5, episodes_per_round=10, epochs=5, seed=0, config=TASK, max_steps=300)
    learned = run(policy, 6, n_episodes=20, seed=100, config=TASK)
    chance = run(RandomDog(1), 6, n_episodes=20, seed=100, config=TASK)
    start = HerdingSimulation(6, 20, 100, TASK).state.goal_distance
    assert learned.success.mean() >= chance.success.mean() + 0.5
    gained = start - learned.final_state.goal_distance
    gained_by_chance = start - chance.final_state.goal_distance
    assert gained.mean() > gained_by_chance.mean() + 20.0


def test_the_policy_is_a_fitted_scikit_learn_classifier_over_eight_actions(policy, demos):
    assert policy.n_features_in_ == 10 and policy.n_iter_ == 30 and len(policy.loss_curve_) == 30
    np.testing.assert_array_equal(policy.classes_, np.arange(8))
    proba = policy.predict_proba(demos.observations[:50])
    assert proba.shape == (50, 8)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(policy.predict(demos.observations[:50]), proba.argmax(axis=1))
    assert 0.5 < policy.score(demos.observations, demos.actions) <= 1.0
    assert policy.loss_curve_[-1] < policy.loss_curve_[0]
    assert policy.get_params()["hidden_layer_sizes"] == (64, 64)
    assert policy.pipeline_.steps[0][0] == "scale" and policy.pipeline_.steps[1][0] == "mlp"


def test_the_default_network_is_the_thesis_one():
    network = BCPolicy(max_iter=1, random_state=0).fit(
        np.random.default_rng(0).normal(size=(30, 10)), np.arange(30) % 8
    ).pipeline_["mlp"]
    assert network.hidden_layer_sizes == (256, 256, 64)
    assert (network.activation, network.solver, network.learning_rate_init) == ("relu", "adam", 1e-3)


def test_act_chooses_for_all_episodes_in_one_call(policy, monkeypatch):
    calls = []
    original = type(policy.pipeline_).predict_proba

    def counted(self, X):
        calls.append(X.shape)
        return original(self, X)

    monkeypatch.setattr(type(policy.pipeline_), "predict_proba", counted)
    result = run(policy, 6, n_episodes=5, seed=3, max_steps=7)
    assert result.steps.max() == 7
    assert calls == [(5, 10)] * 7


def test_training_is_deterministic_under_a_seed(demos):
    a = BCPolicy(max_iter=2, random_state=3, **SMALL).fit(demos)
    b = BCPolicy(max_iter=2, random_state=3, **SMALL).fit(demos)
    np.testing.assert_array_equal(a.predict_proba(demos.observations), b.predict_proba(demos.observations))


def test_a_class_missing_from_the_demonstrations_is_still_a_class(demos):
    rows = demos.actions != 3
    policy = BCPolicy(max_iter=1, random_state=0, **SMALL).fit(demos.select(rows))
    assert policy.predict_proba(demos.observations[:3]).shape == (3, 8)


def test_save_and_load_give_identical_actions(policy, demos, tmp_path):
    path = policy.save(tmp_path / "policy.joblib")
    loaded = BCPolicy.load(path)
    np.testing.assert_array_equal(loaded.predict_proba(demos.observations), policy.predict_proba(demos.observations))
    via_policies = load_policy(str(path))
    assert isinstance(via_policies, BCPolicy)
    a = run(policy, 6, n_episodes=3, seed=9, max_steps=40, record=True)
    b = run(via_policies, 6, n_episodes=3, seed=9, max_steps=40, record=True)
    np.testing.assert_array_equal(a.recording.dog, b.recording.dog)


def test_loading_something_else_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no saved policy at"):
        BCPolicy.load(tmp_path / "missing.joblib")
    joblib.dump({"weights": [1, 2]}, tmp_path / "dict.joblib")
    with pytest.raises(ValueError, match=r"is not a saved BCPolicy \(no 'dogsim.bc.BCPolicy' format tag\)"):
        BCPolicy.load(tmp_path / "dict.joblib")
    (tmp_path / "text.joblib").write_text("just some text")
    with pytest.raises(ValueError, match="is not a saved BCPolicy .joblib could not read it"):
        BCPolicy.load(tmp_path / "text.joblib")
    with pytest.raises(ValueError, match="does not hold a policy: joblib could not read it"):
        load_policy(str(tmp_path / "text.joblib"))
    joblib.dump({"format": "dogsim.bc.BCPolicy", "format_version": 99, "policy": None}, tmp_path / "old.joblib")
    with pytest.raises(ValueError, match="saved in BCPolicy format version 99; this dogsim reads version 1"):
        load_policy(str(tmp_path / "old.joblib"))


def test_bad_arguments_are_refused_by_name(demos, policy):
    with pytest.raises(ValueError, match=r"encoding must be one of \['thesis', 'relative'\], got 'polar'"):
        BCPolicy(encoding="polar").fit(demos)
    with pytest.raises(ValueError, match="the demonstrations are encoded with 'thesis' but the policy's encoding is 'relative'"):
        BCPolicy(encoding="relative").fit(demos)
    with pytest.raises(ValueError, match="the demonstrations must hold at least one sample, got 0"):
        BCPolicy().fit(demos.select(np.zeros(len(demos), bool)))
    with pytest.raises(ValueError, match=r"X must have shape \(n_samples, 10\) for the 'thesis' encoding, got \(4, 7\)"):
        BCPolicy().fit(np.zeros((4, 7)), np.zeros(4, int))
    with pytest.raises(ValueError, match=r"observations must have shape \(n_samples, 10\) for the 'thesis' encoding, got \(3, 14\)"):
        policy.act(np.zeros((3, 14)))
    with pytest.raises(ValueError, match="y must hold integer actions in 0..7"):
        BCPolicy().fit(np.zeros((4, 10)), np.array([0, 1, 8, 2]))
    with pytest.raises(ValueError, match="max_iter must be a positive integer, got 0"):
        BCPolicy(max_iter=0).fit(demos)
    with pytest.raises(ValueError, match=r"hidden_layer_sizes must be a non-empty sequence of positive integers, got \(8, True\)"):
        BCPolicy(hidden_layer_sizes=(8, True)).fit(demos)
    with pytest.raises(ValueError, match="learning_rate_init must be None or a positive finite number, got 0"):
        BCPolicy(learning_rate_init=0).fit(demos)
    with pytest.raises(ValueError, match=r"validation_fraction must be a number in \(0, 1\), got 1.0"):
        BCPolicy(validation_fraction=1.0).fit(demos)
    with pytest.raises(ValueError, match="early stopping needs demonstrations of at least 2 episodes, got 1"):
        BCPolicy(early_stopping=True, max_iter=1).fit(demos.first_episodes(1))
    with pytest.raises(NotFittedError, match="not fitted yet"):
        BCPolicy().act(np.zeros((2, 10)))
    with pytest.raises(NotFittedError, match="not fitted yet"):
        BCPolicy().save("never.joblib")


def test_early_stopping_holds_out_episodes_and_keeps_the_best_epoch(demos):
    policy = BCPolicy(max_iter=30, early_stopping=True, n_iter_no_change=2, random_state=0, **SMALL).fit(demos)
    assert len(policy.validation_scores_) == policy.n_iter_ <= 30
    assert policy.best_validation_score_ == max(policy.validation_scores_)


def test_dagger_adds_labelled_states_of_the_learner_and_refits(demos):
    policy = BCPolicy(max_iter=2, random_state=0, **SMALL)
    result = dagger(policy, demos, rounds=2, episodes_per_round=3, epochs=1, seed=0, config=TASK, max_steps=40)
    assert result.policy is policy and policy.n_iter_ == 2 + 2 * 1
    rounds = result.demonstrations.round
    assert set(rounds.tolist()) == {0, 1, 2}
    for h in result.history[1:]:
        assert h["new_samples"] == int((rounds == h["round"]).sum()) > 0
    assert len(result.demonstrations) == len(demos) + sum(h["new_samples"] for h in result.history[1:])
    new = result.demonstrations.select(rounds == 1)
    assert set(new.episode.tolist()) == {10, 11, 12}  # after the demonstrations' episodes 0..9
    assert [h["round"] for h in result.history] == [0, 1, 2]
    assert result.history[2]["n_samples"] == len(result.demonstrations)
    assert policy.get_params()["warm_start"] is False and policy.get_params()["max_iter"] == 2
    with pytest.raises(ValueError, match="beta must hold one value per round"):
        dagger(policy, demos, rounds=2, beta=[0.5])
    with pytest.raises(ValueError, match=r"beta must be a probability in \[0, 1\] or a sequence of them, one per round, got \[0.5, 2.0\]"):
        dagger(policy, demos, rounds=2, beta=[0.5, 2.0])


def test_the_cli_trains_and_evaluates_a_saved_policy(tmp_path, capsys):
    path = tmp_path / "policy.joblib"
    assert main(["train", "--sheep", "6", "--demos", "3", "--seed", "0", "--epochs", "2", "--max-steps", "30",
                 "--encoding", "relative", "--dagger", "1", "--dagger-episodes", "2", "--dagger-epochs", "1",
                 "-o", str(path), "--json", "--quiet"]) == 0
    import json

    record = json.loads(capsys.readouterr().out)
    assert record["encoding"] == "relative" and record["epochs"] == 3 and len(record["dagger"]) == 1
    assert main(["evaluate", "--policy", str(path), "--sheep", "9", "--episodes", "3", "--seed", "4",
                 "--max-steps", "20", "--json"]) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated["policy"] == str(path) and evaluated["n_sheep"] == 9 and len(evaluated["steps"]) == 3
    assert main(["train", "--sheep", "6", "--demos", "1", "-o", str(tmp_path / "policy.pkl")]) == 2
    assert "-o/--output must end in .joblib" in capsys.readouterr().err


def test_evaluate_reports_a_bc_policy(policy):
    result = evaluate(policy, 6, n_episodes=4, seed=2, max_steps=30, config=TASK)
    assert result.n_episodes == 4 and "BCPolicy" in result.policy


def test_the_default_epochs_depend_on_the_encoding():
    from dogsim.bc import DEFAULT_EPOCHS, default_epochs

    assert BCPolicy().get_params()["max_iter"] is None
    assert default_epochs("thesis") == DEFAULT_EPOCHS["thesis"] == 80
    assert default_epochs("relative") == DEFAULT_EPOCHS["relative"] == 20
    demos = collect_demonstrations(n_sheep=5, n_episodes=1, seed=0, max_steps=10, encoding="relative")
    policy = BCPolicy(encoding="relative", hidden_layer_sizes=(8,), random_state=0).fit(demos)
    assert policy.n_iter_ == 20


def test_the_epochs_of_a_schedule():
    from dogsim.bc import training_epochs

    assert training_epochs(5, "relative") == 20 and training_epochs(5, "relative", schedule="equal_updates") == 160
    assert training_epochs(125, "relative", schedule="equal_updates") == 20
    assert training_epochs(20, "thesis", epochs=10, schedule="equal_updates") == 20
    assert training_epochs(20, "thesis", epochs=10, schedule="equal_updates", reference_demos=10) == 10
    with pytest.raises(ValueError, match="schedule must be one of"):
        training_epochs(5, schedule="adaptive")
    with pytest.raises(ValueError, match="n_demos must be a positive integer, got 0"):
        training_epochs(0)


def test_a_recipe_trains_its_steps_and_dagger_goes_on_from_its_saved_plain_stage(tmp_path):
    from dogsim.bc import CloningRecipe

    recipe = CloningRecipe(n_sheep=6, n_demos=3, epochs=3, hidden_layer_sizes=[16], max_steps=60, dagger_rounds=1,
                           dagger_episodes=2, dagger_epochs=1)
    assert recipe.hidden_layer_sizes == (16,) and recipe.plain.dagger_rounds == 0
    demos = collect_demonstrations(6, 3, 0, max_steps=60)
    plain = recipe.plain.train()
    by_hand = BCPolicy(hidden_layer_sizes=(16,), max_iter=3, random_state=0).fit(demos)
    assert plain.history == [] and plain.policy.n_iter_ == 3 and len(plain.demonstrations) == len(demos)
    np.testing.assert_array_equal(plain.policy.predict_proba(demos.observations), by_hand.predict_proba(demos.observations))
    from_file = recipe.train(plain.policy.save(tmp_path / "plain.joblib"))
    at_once = recipe.train()
    assert [entry["round"] for entry in from_file.history] == [1] and from_file.policy.n_iter_ == 4
    np.testing.assert_array_equal(from_file.policy.predict_proba(demos.observations),
                                  at_once.policy.predict_proba(demos.observations))
    with pytest.raises(ValueError, match="base is the trained plain stage of a recipe with DAgger rounds"):
        recipe.plain.train(plain.policy)
    with pytest.raises(ValueError, match=r"stopped must be one of \['keep', 'skip'\], got 'drop'"):
        CloningRecipe(stopped="drop")
    with pytest.raises(ValueError, match="dagger_rounds must be a non-negative integer, got -1"):
        CloningRecipe(dagger_rounds=-1)
    with pytest.raises(ValueError, match="encoding must be one of"):
        CloningRecipe(encoding="polar")


def test_a_recipe_with_a_vision_radius_clones_the_limited_vision_heuristic():
    from dogsim.bc import CloningRecipe
    from dogsim.env import HerdingConfig

    recipe = CloningRecipe(n_sheep=6, n_demos=2, epochs=1, hidden_layer_sizes=[8], max_steps=30, vision_radius=15.0)
    assert recipe.config().vision_radius == 15.0 and CloningRecipe().config().vision_radius is None
    seeing = collect_demonstrations(6, 2, 0, max_steps=30, config=HerdingConfig(vision_radius=15.0))
    np.testing.assert_array_equal(recipe.demonstrations().observations, seeing.observations)
    assert not np.array_equal(seeing.observations, collect_demonstrations(6, 2, 0, max_steps=30).observations)
    with pytest.raises(ValueError, match="vision_radius must be None or a positive finite number, got 0"):
        CloningRecipe(vision_radius=0)


# -- curriculum ----------------------------------------------------------------------------------


def test_a_curriculum_trains_stage_after_stage_on_new_episodes_warm():
    from dogsim.bc import CurriculumStage, train_curriculum

    stages = [CurriculumStage(4, n_demos=2, epochs=1, start_spread=10.0),
              CurriculumStage(8, n_demos=2, epochs=2, dagger_rounds=1)]
    result = train_curriculum(BCPolicy(random_state=0), stages, max_steps=30, episodes_per_round=2, dagger_epochs=1)
    d = result.demonstrations
    assert sorted(set(d.n_sheep.tolist())) == [4, 8]
    # stage 0: episodes 0-1, stage 1: episodes 2-3, its DAgger round: episodes 4-5; no reuse
    assert sorted(set(d.episode[d.n_sheep == 4].tolist())) == [0, 1]
    assert sorted(set(d.episode[d.n_sheep == 8].tolist())) == [2, 3, 4, 5]
    assert result.policy.n_iter_ == 1 + 2 + 1
    assert [(h["stage"], h["kind"]) for h in result.history] == [(0, "demonstrations"), (1, "demonstrations"), (1, "dagger")]
    # the first stage's sheep started within +-10 of the start square's middle (112.5)
    first = d.select((d.n_sheep == 4) & (d.step == 0)).observations[:, 2:4]  # the furthest sheep
    assert (np.abs(first - 112.5) <= 10.0).all()


def test_curriculum_bad_input_names_the_value():
    from dogsim.bc import CurriculumStage, parse_curriculum, stage_config, train_curriculum

    with pytest.raises(ValueError, match="curriculum must list at least one stage"):
        parse_curriculum("")
    with pytest.raises(ValueError, match="stages must be a non-empty sequence"):
        train_curriculum(BCPolicy(), [])
    with pytest.raises(ValueError, match="n_sheep must be a positive integer, got 0"):
        parse_curriculum("0,10", n_demos=4)
    with pytest.raises(ValueError, match="needs demonstrations or DAgger rounds, got n_demos=0"):
        CurriculumStage(10, n_demos=0)
    with pytest.raises(ValueError, match="n_demos must be a non-negative integer, got -2"):
        parse_curriculum("5:-2")
    with pytest.raises(ValueError, match=r"start_spread 200 puts the start square at \[-87.5, 312.5\]\^2, outside the field"):
        stage_config(HerdingConfig(), 200.0)
    with pytest.raises(ValueError, match=r"start_spread must be at most half the field's side \(200\).*got 250"):
        stage_config(HerdingConfig.thesis_chapter3(), 250.0)
    with pytest.raises(ValueError, match="N\\[:DEMOS\\[:SPREAD\\]\\] with numbers, got 'five'"):
        parse_curriculum("five,10", n_demos=4)


def test_dogsim_train_takes_a_curriculum(tmp_path, capsys):
    out = tmp_path / "dog.joblib"
    code = main(["train", "--curriculum", "4:1,6:1", "--epochs", "1", "--max-steps", "20", "-o", str(out),
                 "--json", "--quiet"])
    assert code == 0 and out.exists()
    import json

    summary = json.loads(capsys.readouterr().out)
    assert [s["n_sheep"] for s in summary["curriculum"]] == [4, 6] and summary["epochs"] == 2


def test_a_linear_schedule_lowers_the_step_epoch_by_epoch_and_the_default_keeps_it(demos):
    from dogsim.bc import DEFAULT_TRAINING

    assert DEFAULT_TRAINING["thesis"]["lr_schedule"] == "constant"
    policy = BCPolicy(max_iter=4, random_state=0, learning_rate_init=2e-3, lr_schedule="linear").fit(demos)
    # after epoch e of 4 (0-based) began, Adam's step was 2e-3 * (1 - e / 4): the last one 5e-4
    assert policy.learning_rate_ == pytest.approx(5e-4)
    steady = BCPolicy(encoding="relative", max_iter=3, random_state=0).fit(
        collect_demonstrations(6, 2, 0, encoding="relative", max_steps=30))
    assert steady.learning_rate_ == 1e-3
