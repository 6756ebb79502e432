"""Contract check of packages: every problem reported at once, naming package, key, node list."""

import pytest

from spheral import ContractError, DataBase, Field, NodeList
from spheral.physics import Physics
from spheral.plugins import check
from spheral.state import (
    IncrementBoundedState,
    IncrementState,
    PureReplaceState,
    ReplaceState,
    UpdatePolicyBase,
)
from spheral._plugin_contract import find_problems


class Toy(Physics):
    """A package built from two callables: ``enroll_state(db, state)``, ``enroll_derivs``."""

    def __init__(self, name, enroll_state=None, enroll_derivs=None):
        super().__init__()
        self._name = name
        self._state = enroll_state or (lambda db, state: None)
        self._derivs = enroll_derivs or (lambda db, derivs: None)
        self._scratch = {}

    def label(self):
        return self._name

    def field(self, name, nl, shape=()):
        """Package-owned durable field, created once and registered every time."""
        key = (name, nl.name, shape)
        if key not in self._scratch:
            self._scratch[key] = Field(name, nl, shape)
        return self._scratch[key]

    def register_state(self, db, state):
        self._state(db, state)

    def register_derivatives(self, db, derivs):
        self._derivs(db, derivs)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        pass

    def dt(self, db, state, derivs, t):
        return (1.0, "toy")


class Custom(UpdatePolicyBase):
    def update(self, key, state, derivs, multiplier, t, dt):
        pass


@pytest.fixture
def db():
    return DataBase([NodeList("gas", n=4, dim=2), NodeList("dust", n=3, dim=2)])


def kinematics(label, velocity_wildcard=True, accel_name="delta velocity hydro"):
    """position += v dt, velocity += a dt on every node list: a complete, valid package."""
    pkg = Toy(label)

    def state(db, st):
        for nl in db.node_lists:
            st.enroll(nl.position, IncrementState())
            st.enroll(nl.velocity, IncrementState(wildcard_derivs=velocity_wildcard))

    def derivs(db, dv):
        for nl in db.node_lists:
            dv.enroll(pkg.field("delta position", nl, (nl.dim,)))
            dv.enroll(pkg.field(accel_name, nl, (nl.dim,)))

    pkg._state, pkg._derivs = state, derivs
    return pkg


def accel_only(label, name="delta velocity gravity", shape=None, node_lists=None):
    """Contributes one acceleration field and nothing else (relies on another's policy)."""
    pkg = Toy(label)

    def derivs(db, dv):
        for nl in db.node_lists:
            if node_lists is None or nl.name in node_lists:
                dv.enroll(pkg.field(name, nl, shape or (nl.dim,)))

    pkg._derivs = derivs
    return pkg


def test_valid_package_and_combination_pass(db):
    check(kinematics("hydro"), db)
    check([kinematics("hydro"), accel_only("gravity")], db)
    assert find_problems(kinematics("hydro"), db) == []


def test_missing_delta_derivative_names_package_key_node_list(db):
    """A non-wildcard increment without its derivative is a contract error."""
    pkg = kinematics("hydro", velocity_wildcard=False)
    original = pkg._derivs

    def derivs(db, dv):
        original(db, dv)
        dv.remove("delta velocity hydro|dust")

    pkg._derivs = derivs
    with pytest.raises(ContractError) as info:
        check(pkg, db)
    problems = info.value.problems
    assert [(p.package, p.key, p.node_list) for p in problems] == [
        ("hydro", "velocity|dust", "dust")]
    assert "'delta velocity...'" in problems[0].message
    msg = str(info.value)
    assert "package 'hydro', key 'velocity|dust', node list 'dust'" in msg


def test_wildcard_increment_without_a_derivative_is_legal_but_warned(db):
    """The spec's rule: a wildcard increment with no matching derivative leaves the field
    on that node list as it is. The check accepts it and warns once, naming the place."""
    from spheral.integrators import SpheralWarning

    pkg = kinematics("hydro")
    original = pkg._derivs

    def derivs(db, dv):
        original(db, dv)
        dv.remove("delta velocity hydro|dust")

    pkg._derivs = derivs
    with pytest.warns(SpheralWarning, match=r"package 'hydro', key 'velocity\|dust', node list "
                      r"'dust'.*leaves the field as it is"):
        check(pkg, db)


def test_non_wildcard_increment_with_two_derivatives_names_both_packages(db):
    with pytest.raises(ContractError) as info:
        check([kinematics("hydro", velocity_wildcard=False), accel_only("gravity")], db)
    problems = info.value.problems
    assert {(p.package, p.key) for p in problems} == {
        ("hydro", "velocity|gas"), ("hydro", "velocity|dust")}
    msg = problems[0].message
    assert "wildcard_derivs=False" in msg and "from 'gravity'" in msg and "from 'hydro'" in msg


def test_derivative_shape_and_node_list_mismatch(db):
    with pytest.raises(ContractError) as info:
        check([kinematics("hydro"), accel_only("gravity", shape=(3,), node_lists={"gas"})], db)
    (p,) = info.value.problems
    assert (p.package, p.key, p.node_list) == ("hydro", "velocity|gas", "gas")
    assert "'delta velocity gravity|gas' (from package 'gravity') has value shape (3,)" in p.message

    # a field enrolled under another node list's key cannot be: keys come from the field;
    # a non-Field entry under a derivative key is reported by type
    def scalar_entry(db, dv):
        dv.enroll("delta velocity odd|gas", 1.0)

    with pytest.raises(ContractError, match=r"'delta velocity odd\|gas'.* is a float, expected a Field"):
        check([kinematics("hydro"), Toy("odd", enroll_derivs=scalar_entry)], db)


def test_replacement_policies_need_new_fields_and_replace_state_its_fallback(db):
    gas = db.node_lists[0]
    pkg = Toy("density")
    rho = Field("mass density", gas)
    eps = Field("specific thermal energy", gas)

    def state(db, st):
        st.enroll(rho, PureReplaceState())
        st.enroll(eps, ReplaceState())

    def derivs(db, dv):
        # "new " + field name on the node list gives the key "new " + full state key
        dv.enroll(pkg.field("new specific thermal energy", gas))

    pkg._state, pkg._derivs = state, derivs
    with pytest.raises(ContractError) as info:
        check(pkg, db)
    by_key = {}
    for p in info.value.problems:
        by_key.setdefault(p.key, []).append(p.message)
    assert any("replacement field 'new mass density|gas'" in m for m in by_key["mass density|gas"])
    # ReplaceState has its replacement, but not the derivative its increment fallback reads
    (eps_msg,) = by_key["specific thermal energy|gas"]
    assert "falls back to an increment" in eps_msg and "CheapSynchronousRK2" in eps_msg
    assert "'delta specific thermal energy...'" in eps_msg


def test_dependencies_must_name_policy_controlled_fields(db):
    gas = db.node_lists[0]
    pkg = kinematics("hydro")
    base_state, base_derivs = pkg._state, pkg._derivs
    h = Field("H smooth", gas)

    def state(db, st):
        base_state(db, st)
        st.enroll(gas.mass)
        st.enroll(h, Custom(depends_on=("mass", "positon", "velocity")))

    pkg._state = state
    with pytest.raises(ContractError) as info:
        check(pkg, db)
    msgs = {p.message for p in info.value.problems if p.key == "H smooth|gas"}
    assert len(msgs) == 2
    assert any("'mass', which is registered but controlled by no policy" in m for m in msgs)
    assert any("'positon', which is not a registered field name (did you mean ['position']"
               in m for m in msgs)


def test_cycles_are_reported_with_the_chain(db):
    gas = db.node_lists[0]
    a, b, c = (Field(n, gas) for n in ("alpha", "beta", "gamma"))

    def state(db, st):
        st.enroll(a, Custom(depends_on=("beta",)))
        st.enroll(b, Custom(depends_on=("alpha", "beta")))  # self-dependency is harmless
        st.enroll(c, Custom(depends_on=("alpha",)))

    with pytest.raises(ContractError) as info:
        check(Toy("loops", enroll_state=state), db)
    (p,) = info.value.problems
    assert p.package == "loops" and p.key == "alpha|gas"
    assert "'alpha' -> 'beta' -> 'alpha'" in p.message


def test_dangling_increment_derivative(db):
    with pytest.raises(ContractError) as info:
        check(accel_only("gravity", node_lists={"gas"}), db)
    (p,) = info.value.problems
    assert (p.package, p.key, p.node_list) == ("gravity", "delta velocity gravity|gas", "gas")
    assert "read by no update policy" in p.message


def test_every_problem_at_once_and_registration_errors(db):
    gas = db.node_lists[0]
    rho = Field("mass density", gas)

    def bad_state(db, st):
        st.enroll(gas.position, IncrementState())  # re-enrolled like hydro's: not a problem
        st.enroll(rho, IncrementBoundedState(0.0, 10.0, depends_on=("pressure",)))

    def bad_derivs(db, dv):
        raise RuntimeError("forgot to allocate")

    broken = Toy("broken", bad_state, bad_derivs)
    with pytest.raises(ContractError) as info:
        check([kinematics("hydro"), broken], db)
    problems = info.value.problems
    assert len(problems) == 3
    assert {p.key for p in problems} == {"-", "mass density|gas"}
    assert {p.package for p in problems} == {"broken"}
    assert "register_derivatives raised RuntimeError: forgot to allocate" in str(info.value)
    assert str(info.value).startswith("contract check of 'hydro' + 'broken' found 3 problem(s)")


def test_check_rejects_non_packages(db):
    with pytest.raises(ContractError, match="not spheral.Physics packages"):
        check([kinematics("hydro"), object()], db)
    with pytest.raises(ContractError, match="got int"):
        check(3, db)


def test_hook_writes_must_name_state_fields(db):
    pkg = kinematics("hydro")
    pkg.hook_writes = ("position",)
    assert find_problems(pkg, db) == []
    pkg.hook_writes = ("positon", "velocity")
    (p,) = find_problems(pkg, db)
    assert (p.package, p.key) == ("hydro", "hook_writes")
    assert "'positon'" in p.message and "did you mean 'position'" in p.message
    pkg.hook_writes = "position"
    (p,) = find_problems(pkg, db)
    assert "collection of field names" in p.message
    pkg.hook_writes = None
    assert find_problems(pkg, db) == []
