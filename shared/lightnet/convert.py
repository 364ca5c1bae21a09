"""``lightnet convert scene.xml -o scene.yaml``: a Mitsuba XML scene written as a lightnet scene file.

The YAML is what ``lightnet render scene.xml`` renders: the same translation, validated before
it is written, with every approximation listed in a comment at its top.
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

from .errors import LightnetError


def add_commands(sub) -> None:
    c = sub.add_parser("convert", help="write a Mitsuba XML scene as a lightnet YAML scene")
    c.add_argument("scene", help="Mitsuba 0.6 or 3 scene (.xml)")
    c.add_argument("-o", "--output", required=True, help="the .yaml file to write (in the XML's folder or above it)")
    c.set_defaults(func=cmd_convert)


def cmd_convert(a) -> int:
    from .documents import is_json
    from .scene.description import parse_scene
    from .scene.readers import NATIVE_SUFFIXES, SCENE_READERS, scene_reader

    src, out = Path(a.scene), Path(a.output)
    reader = scene_reader(src)   # the table of scene readers: an unknown suffix names the known ones
    if reader.native:
        foreign = ", ".join(s for s, r in SCENE_READERS.items() if not r.native)
        raise LightnetError(f"{src}: already a lightnet scene; convert reads the other formats ({foreign})")
    if out.suffix.lower() not in NATIVE_SUFFIXES:
        raise LightnetError(f"{out}: the output must be a lightnet scene file ({', '.join(NATIVE_SUFFIXES)}), "
                            f"got {out.suffix or 'no suffix'!r}")
    if out.resolve() == src.resolve():
        raise LightnetError(f"{out}: would overwrite the scene being converted")
    ms = reader.read(src)   # the lightnet document it translates to, and what it approximated
    out_dir = out.resolve().parent
    if not ms.base_dir.is_relative_to(out_dir):
        raise LightnetError(f"{out}: write it into {ms.base_dir} or a folder above it: a scene's mesh files "
                            "must lie inside the scene file's folder")
    prefix = ms.base_dir.relative_to(out_dir)
    for s in ms.doc["shapes"]:
        if "file" in s:
            s["file"] = (prefix / s["file"]).as_posix()
    for m in list(ms.doc.get("materials", {}).values()) + [s.get("material") for s in ms.doc["shapes"]]:
        for key in ("reflectance", "diffuse_reflectance"):
            tex = m.get(key) if isinstance(m, dict) else None
            if isinstance(tex, dict) and "filename" in tex:   # a texture's image (scene/textures.py)
                tex["filename"] = (prefix / tex["filename"]).as_posix()
    parse_scene(ms.doc, out_dir, source=str(src))  # what is written must load
    head = [f"# lightnet scene converted from {src.name} by 'lightnet convert'"]
    head += [f"# approximated or skipped: {w}" for w in ms.warnings]
    if is_json(out.name):
        import json
        text = json.dumps(ms.doc, indent=1)
    else:
        text = "\n".join(head) + "\n" + yaml.safe_dump(ms.doc, sort_keys=False, default_flow_style=None, width=120)
    try:
        out.write_text(text)
    except OSError as exc:
        raise LightnetError(f"{out}: cannot write ({exc.strerror or exc})") from None
    for w in ms.warnings:
        print(f"lightnet: warning: {w}", file=sys.stderr)
    print(f"{out}: {len(ms.doc['shapes'])} shapes, {len(ms.doc['materials'])} materials, "
          f"{len(ms.warnings)} warnings")
    return 0
