"""A recording stand-in for ``UILayout``: panels draw into it, tests check every name they used exists."""

from __future__ import annotations

import bpy


class OperatorCall:
    """What ``layout.operator()`` returns: records the properties a panel sets on the button."""

    def __init__(self, log: list, idname: str):
        object.__setattr__(self, "_log", log)
        object.__setattr__(self, "_idname", idname)

    def __setattr__(self, name, value):
        self._log.append(("operator_prop", self._idname, name, value))


class RecordingLayout:
    """Records ``prop``/``operator``/``label``/``template_list`` calls; sub-layouts share the log.

    Only methods a real ``UILayout`` has are defined, so a panel calling a
    method that does not exist fails here too.
    """

    def __init__(self, log: list | None = None, outline: list | None = None, depth: int = 0):
        self.log = [] if log is None else log
        self.outline = [] if outline is None else outline  # (depth, text) for a drawn figure of the panel
        self.depth = depth
        self.active = True
        self.enabled = True
        self.alert = False
        self.use_property_split = False
        self.use_property_decorate = False
        self.scale_x = self.scale_y = 1.0

    def _sub(self, *_a, **_k):
        return RecordingLayout(self.log, self.outline, self.depth + 1)

    row = column = box = split = column_flow = grid_flow = _sub

    def prop(self, data, property, **kwargs):
        self.log.append(("prop", data, property, kwargs))
        rna = data.bl_rna.properties.get(property) if hasattr(data, "bl_rna") else None
        name = kwargs.get("text") or (rna.name if rna is not None else property)
        value = getattr(data, property, "?")
        if isinstance(value, bpy.types.ID):
            value = value.name
        elif isinstance(value, float):
            value = f"{value:.3g}"
        self.outline.append((self.depth, f"{name}: [{value}]" if name else f"[{value}]"))

    def operator(self, operator, **kwargs):
        self.log.append(("operator", operator, kwargs))
        label = kwargs.get("text")
        if label is None:
            try:
                label = operator_rna(operator).name
            except (AttributeError, KeyError):
                label = operator
        self.outline.append((self.depth, f"({label or kwargs.get('icon', '')})"))
        return OperatorCall(self.log, operator)

    def label(self, *, text="", icon="NONE", **kwargs):
        self.log.append(("label", text, icon))
        self.outline.append((self.depth, text))

    def separator(self, **kwargs):
        self.log.append(("separator",))
        self.outline.append((self.depth, ""))

    def template_list(self, listtype_name, list_id, dataptr, propname, active_dataptr, active_propname, **kwargs):
        self.log.append(("template_list", listtype_name, dataptr, propname, active_dataptr, active_propname))
        self.outline.append((self.depth, f"<list of {propname}: {len(getattr(dataptr, propname))} item(s)>"))


def outline_text(outline: list) -> str:
    """The recorded calls as an indented text figure of the panel (for the README's user guide)."""
    return "\n".join("  " * depth + text for depth, text in outline)


def operator_rna(idname: str):
    """The RNA of operator ``idname`` ('kinect.bake'); raises if no such operator is registered."""
    module, name = idname.split(".")
    return getattr(getattr(bpy.ops, module), name).get_rna_type()


def check_log(log: list) -> list[str]:
    """Every problem in a recorded draw: missing properties, operators, operator properties, UI lists, icons."""
    problems = []
    icons = bpy.types.UILayout.bl_rna.functions["prop"].parameters["icon"].enum_items.keys()
    for entry in log:
        kind = entry[0]
        if kind == "prop":
            _, data, name, kwargs = entry
            if data.bl_rna.properties.get(name) is None:
                problems.append(f"{type(data).__name__} has no property {name!r}")
            icon = kwargs.get("icon")
            if icon and icon not in icons:
                problems.append(f"unknown icon {icon!r}")
        elif kind == "operator":
            _, idname, kwargs = entry
            try:
                operator_rna(idname)
            except (AttributeError, KeyError) as e:
                problems.append(f"no operator {idname!r} ({e})")
            icon = kwargs.get("icon")
            if icon and icon not in icons:
                problems.append(f"unknown icon {icon!r}")
        elif kind == "operator_prop":
            _, idname, name, _value = entry
            if operator_rna(idname).properties.get(name) is None:
                problems.append(f"operator {idname!r} has no property {name!r}")
        elif kind == "label":
            _, text, icon = entry
            if icon and icon != "NONE" and icon not in icons:
                problems.append(f"unknown icon {icon!r} on label {text!r}")
        elif kind == "template_list":
            _, listtype, data, propname, active_data, active_prop = entry
            if not hasattr(bpy.types, listtype):
                problems.append(f"no UIList {listtype!r}")
            if data.bl_rna.properties.get(propname) is None:
                problems.append(f"{type(data).__name__} has no collection {propname!r}")
            if active_data.bl_rna.properties.get(active_prop) is None:
                problems.append(f"{type(active_data).__name__} has no index {active_prop!r}")
    return problems
