"""Caption templates that tag themselves: HumanML3D-style sentences with ``lemma/POS`` tokens.

A template is plain words with ``{slot}`` fillers. Every word is tagged from the small lexicon below (lemma and
universal POS tag, as spaCy writes them in HumanML3D's texts); a word the lexicon does not know may carry its
tag inline as ``word/POS`` or ``word/lemma/POS``. An untagged unknown word is a bug and raises, so every caption
the library writes has a tag for every token.
"""
from __future__ import annotations

import numpy as np

from simdiff.data.folder import Caption

# word -> (lemma, POS). Verbs list their inflected forms; the lemma is what HumanML3D's token field holds.
_LEX: dict[str, tuple[str, str]] = {}


def _add(pos: str, words: str) -> None:
    for entry in words.split():
        word, _, lemma = entry.partition(":")
        _LEX[word] = (lemma or word, pos)


_add("DET", "a an the his her their its both every each few")
_add("NOUN", "person man woman figure human someone:someone body arm arms:arm hand hands:hand leg legs:leg foot feet:foot "
     "knee knees:knee head circle circles:circle step steps:step jump jumps:jump hop hops:hop kick kicks:kick "
     "punch punches:punch place spot side direction time times:time pace speed motion waist hips:hip hip "
     "squat squats:squat lunge lunges:lunge crouch bow air ground jog run walk stretch jack jacks:jack "
     "front back left right turn turns:turn spin skip forward distance position chest fist fists:fist shoulder "
     "shoulders:shoulder stance degrees:degree")
_add("PRON", "someone somebody they he she it himself herself themselves them")
_add("VERB", "walks:walk walking:walk walk jogs:jog jogging:jog runs:run running:run sprints:sprint moves:move "
     "moving:move steps:step stepping:step turns:turn turning:turn jumps:jump jumping:jump hops:hop hopping:hop "
     "skips:skip skipping:skip squats:squat squatting:squat lunges:lunge lunging:lunge kicks:kick kicking:kick "
     "punches:punch punching:punch throws:throw waves:wave waving:wave swings:swing swinging:swing rotates:rotate "
     "rotating:rotate circles:circle circling:circle crouches:crouch crouching:crouch spins:spin spinning:spin "
     "stands:stand standing:stand stretches:stretch stretching:stretch bows:bow bowing:bow leaps:leap does:do "
     "do performs:perform raises:raise raising:raise lifts:lift lifting:lift lowers:lower bends:bend bending:bend "
     "holds:hold holding:hold goes:go looks:look shifts:shift sways:sway rests:rest resting:rest makes:make "
     "takes:take crosses:cross sidesteps:sidestep shuffles:shuffle bounces:bounce reaches:reach paces:pace "
     "marches:march marching:march kneels:kneel sinks:sink lands:land landing:land comes:come greets:greet "
     "stops:stop starts:start bent:bend raised:raise extended:extend spread:spread placed:place")
_add("ADV", "forward forwards:forward backward backwards:backward backwards sideways slowly quickly fast briskly "
     "gently casually calmly energetically slightly then again around up down away still once twice in_place "
     "repeatedly far high low deeply steadily lightly vigorously clockwise counterclockwise together apart "
     "overhead straight continuously briefly upward outward back")
_add("ADJ", "left right slow fast quick big small large wide long short deep shallow high low full half "
     "quick brisk light heavy little several single other normal relaxed small circular straight same idle "
     "upright clockwise counterclockwise counter-clockwise first second outstretched")
_add("NUM", "two three four five six seven eight nine ten ninety 90 180 360")
_add("ADP", "in on with to of at around from into over across for by along while like toward towards behind")
_add("CCONJ", "and or but")
_add("ADJ", "possible steady broad happy")
_add("ADV", "happily as")
_add("VERB", "sneaks:sneak crouched:crouch spreading:spread swinging:swing leans:lean")
_add("ADP", "above out")
_add("SCONJ", "while as before after")
_add("PART", "to")
_add("AUX", "is are")

SUBJECTS = ("a person", "a man", "a woman", "someone", "the person", "a figure", "the man", "a human", "the woman")
COUNT_WORDS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six", 7: "seven", 8: "eight"}
TIMES = {1: "once", 2: "twice", 3: "three times", 4: "four times", 5: "five times", 6: "six times"}


def tag(sentence: str) -> tuple[str, tuple[str, ...]]:
    """(caption text, ``lemma/POS`` tokens) for a filled template."""
    words, tokens = [], []
    for raw in sentence.split():
        parts = raw.split("/")
        word = parts[0]
        if len(parts) == 3:
            lemma, pos = parts[1], parts[2]
        elif len(parts) == 2:
            lemma, pos = word, parts[1]
        elif word in _LEX:
            lemma, pos = _LEX[word]
        else:
            raise KeyError(f"caption word {word!r} has no POS tag (add it to the lexicon or write it as word/POS)")
        words.append(word.replace("_", " "))
        tokens.append(f"{lemma.replace('_', ' ')}/{pos}")
    text = " ".join(words)
    return text + ".", tuple(tokens)


def make_captions(templates: list[str], slots: dict[str, str], rng: np.random.Generator, count: int) -> list[Caption]:
    """Pick ``count`` distinct templates, fill them (a fresh subject each), tag them."""
    chosen = rng.choice(len(templates), size=min(count, len(templates)), replace=False)
    out = []
    for i in chosen:
        fill = dict(slots, subj=SUBJECTS[int(rng.integers(len(SUBJECTS)))])
        sentence = " ".join(templates[int(i)].format(**fill).split())
        text, tokens = tag(sentence)
        out.append(Caption(text=text, tokens=tokens))
    return out
