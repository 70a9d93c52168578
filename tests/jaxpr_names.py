"""What a jaxpr says of the functions it traced: the name stacks of its equations, nested
jaxprs (scan, cond, pjit bodies) included; tests use it to check which operators a scene
compiles."""


def name_stacks(jaxpr, acc=None) -> set:
    """Every equation's name stack (as text) in ``jaxpr`` and the jaxprs nested in it."""
    acc = set() if acc is None else acc
    for eqn in jaxpr.eqns:
        acc.add(str(eqn.source_info.name_stack))
        for value in eqn.params.values():
            for sub in value if isinstance(value, (list, tuple)) else [value]:
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    name_stacks(inner, acc)
    return acc
