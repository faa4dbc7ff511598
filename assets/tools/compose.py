"""Python version of the Rust scene composition (plain string substitution), used to validate assets.

compose(objects, robot_pos=...) -> MJCF string. objects: list of (kind_path, name, (x,y,z), (w,x,y,z)),
kind_path relative to assets/, e.g. "objects/akita_black_bowl".
"""
import os
import re

ASSETS = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))


def section(text, tag):
    m = re.search(rf"<{tag}>(.*?)</{tag}>", text, re.S)
    return m.group(1) if m else ""


def fmt(v):
    return " ".join(repr(float(x)) for x in v)


def compose(objects, robot_pos=(-0.66, 0.0, 0.912), width=256, height=256, shadow=2048, samples=4):
    base = open(os.path.join(ASSETS, "scene_base.xml")).read()
    assets, bodies, acts, contacts, tendons, equalities = [], [], [], [], [], []
    seen = set()
    items = [("robot/panda", "panda", robot_pos, (1, 0, 0, 0))] + list(objects)
    for kind, name, pos, quat in items:
        text = open(os.path.join(ASSETS, kind + ".xml")).read()
        if kind not in seen:
            seen.add(kind)
            assets.append(section(text, "asset"))
        for tag, dst in (("worldbody", bodies), ("actuator", acts), ("contact", contacts),
                         ("tendon", tendons), ("equality", equalities)):
            s = section(text, tag)
            s = s.replace("{name}", name).replace("{pos}", fmt(pos)).replace("{quat}", fmt(quat))
            dst.append(s)
    out = (base.replace("{offwidth}", str(width)).replace("{offheight}", str(height))
           .replace("{shadowsize}", str(shadow)).replace("{offsamples}", str(samples))
           .replace("<!-- SAFECAST:ASSETS -->", "\n".join(assets))
           .replace("<!-- SAFECAST:WORLDBODY -->", "\n".join(bodies))
           .replace("<!-- SAFECAST:ACTUATORS -->", "\n".join(acts))
           .replace("<!-- SAFECAST:CONTACTS -->", "\n".join(contacts))
           .replace("<!-- SAFECAST:TENDONS -->", "\n".join(tendons))
           .replace("<!-- SAFECAST:EQUALITIES -->", "\n".join(equalities)))
    return out


def load(objects, **kw):
    import mujoco
    return mujoco.MjModel.from_xml_string(compose(objects, **kw))
