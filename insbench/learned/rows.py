"""The learned rows made from the registry's table (insbench.protocol.registry): one class per
regressor in each family, named and placed as the table names them, so a depth or a family is
one line there and every row pickles and imports by its qualified name."""

from ..protocol.registry import REGRESSORS, class_name, row_name


def make_rows(family, bases, namespace):
    """Make a family's rows into a module's namespace.

    Parameters
    ----------
    family : str
        A key of FAMILIES.
    bases : dict
        The family's base class per kind of regressor: "ridge" (its own parameters) and
        "convnet" (the Table 2 depths').
    namespace : dict
        The globals of the family's module (the registry's FAMILIES names it), which the
        classes join.

    Returns
    -------
    dict
        {regressor: class}.
    """
    rows = {}
    for regressor in REGRESSORS:
        name = row_name(family, regressor)
        base = bases["ridge" if regressor == "ridge" else "convnet"]
        cls = type(
            class_name(name),
            (base,),
            {
                "__module__": namespace["__name__"],
                "__doc__": f"``{name}``: {base.__name__} with the {regressor} regressor.",
                "name": name,
                "family": family,
                "regressor": regressor,
            },
        )
        namespace[cls.__name__] = rows[regressor] = cls
    return rows
