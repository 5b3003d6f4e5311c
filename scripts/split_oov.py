"""Write the out-of-vocabulary instruction sets `instructions/oov/dev.toml` and `test.toml`.

    python scripts/split_oov.py

The cases below were written by hand, as a person who has not read the scene files would say
them (issue 21). They are the one source: edit them here and rerun; never edit the two TOML
files by hand. The split is fixed: for every (scene, kind) group, in the order written, a
`random.Random(f"{SEED}:{scene}:{kind}")` shuffle, the first round(0.45 n) go to dev, the rest
to test. `tests/bench/test_oov_instructions.py` checks the rules.
"""
from __future__ import annotations

import random
from collections import defaultdict
from pathlib import Path

SEED = 21
DEV_SHARE = 0.45
KIND_ORDER = ("paraphrase", "synonym", "absent", "negation", "typo")

# scene -> kind -> [(text, target)]; target "none" for absent
CASES: dict[str, dict[str, list[tuple[str, str]]]] = {
    "kitchen": {
        "paraphrase": [
            ("Where do we keep the butter so it doesn't melt?", "fridge"),
            ("The yoghurt needs to go somewhere chilly.", "fridge"),
            ("I'm parched; is there any orange juice left?", "fridge"),
            ("This leftover lasagne has to stay chilled until tomorrow.", "fridge"),
            ("Where do the kettle and the toaster sit?", "counter"),
            ("There's paint all over my fingers.", "sink"),
            ("I need to rinse out this muddy jam jar.", "sink"),
            ("Where can I fill the kettle?", "sink"),
            ("The cycle's finished, so let's empty the racks of plates and cutlery.", "dishwasher"),
            ("I'd like to fry a couple of eggs.", "stove"),
            ("Let's roast a chicken for Sunday lunch.", "stove"),
            ("Where can I simmer this soup?", "stove"),
            ("Where are the tinned tomatoes kept?", "pantry"),
            ("We're out of rice and lentils, can you check the stores?", "pantry"),
            ("Where do the potato peelings go?", "trash bin"),
            ("I've got an empty crisp packet to get rid of.", "trash bin"),
            ("Where shall we all gather for supper tonight?", "dining table"),
            ("I want to look up a recipe for flapjacks.", "shelf"),
            ("I'd like to perch on a high stool for a quick bite.", "kitchen island"),
        ],
        "synonym": [
            ("Take me to the Frigidaire.", "fridge"),
            ("Go to the Aga.", "stove"),
            ("Head over to the gas rings.", "stove"),
            ("The spigot, please.", "sink"),
            ("Go to the benchtop.", "counter"),
            ("Take me to the dustbin.", "trash bin"),
            ("Drive to the storeroom.", "pantry"),
            ("Go over to the bookcase.", "shelf"),
            ("Take me to the Welsh dresser.", "shelf"),
            ("Go to the machine that does the plates for me.", "dishwasher"),
        ],
        "absent": [
            ("Take me to the paddling pool.", "none"),
            ("Drive over to the piano.", "none"),
            ("Where's the bathtub?", "none"),
            ("Take me to the sofa, please.", "none"),
            ("Go to the aquarium.", "none"),
            ("I'd like to go to the ironing board.", "none"),
            ("Head to the treadmill.", "none"),
        ],
        "negation": [
            ("Somewhere to eat, but not at the breakfast bar.", "dining table"),
            ("I want the open storage, not the pantry.", "shelf"),
            ("Go to an appliance, but neither the fridge nor the stove.", "dishwasher"),
            ("A work surface that isn't the kitchen island.", "counter"),
            ("I want cold water, but not from the tap.", "fridge"),
        ],
        "typo": [
            ("Go to the refridgerator.", "fridge"),
            ("Take me to the dishwaser.", "dishwasher"),
            ("Drive to the kitchen tabel.", "dining table"),
            ("Go to the cuboard, please.", "pantry"),
            ("Take me to the ovan.", "stove"),
            ("Head over to the kitchen iland.", "kitchen island"),
        ],
    },
    "living_room": {
        "paraphrase": [
            ("I fancy a snooze with my feet up.", "sofa"),
            ("Where can the three of us squeeze in side by side?", "sofa"),
            ("The picture keeps freezing on the screen.", "tv stand"),
            ("Can I plug my Xbox in somewhere?", "tv stand"),
            ("Where's the set-top box?", "tv stand"),
            ("Where did I leave the glossy weekend supplement?", "coffee table"),
            ("I want to lay out the jigsaw puzzle in the middle of the room.", "coffee table"),
            ("I want a comfy spot just big enough for one person.", "armchair"),
            ("I need somewhere to set my glass of wine down next to the sofa.", "side table"),
            ("It's getting gloomy in here.", "floor lamp"),
            ("I can barely see a thing in here.", "floor lamp"),
            ("I fancy a good crime paperback.", "bookshelf"),
            ("I want to look up a word in the dictionary.", "bookshelf"),
            ("The leaves on the rubber tree are looking droopy.", "plant"),
            ("Something in the corner needs fresh compost.", "plant"),
            ("Where do we keep the Monopoly set?", "cabinet"),
            ("Pour me a whisky from the decanter.", "cabinet"),
            ("I'd like to go over my arpeggios before my lesson.", "piano"),
            ("Where can I tinkle the ivories?", "piano"),
        ],
        "synonym": [
            ("Take me to the chesterfield.", "sofa"),
            ("Go to the davenport.", "sofa"),
            ("Go to the telly.", "tv stand"),
            ("Take me over to the goggle box.", "tv stand"),
            ("Drive to the wingback.", "armchair"),
            ("Go to the credenza.", "cabinet"),
            ("Take me to the Steinway.", "piano"),
            ("Go to the fig tree.", "plant"),
            ("Go to the tall thing with the shade on top.", "floor lamp"),
        ],
        "absent": [
            ("Take me to the fireplace.", "none"),
            ("Go to the fish tank.", "none"),
            ("Drive to the dishwasher.", "none"),
            ("Where's the grandfather clock?", "none"),
            ("Take me to the dartboard.", "none"),
            ("Head over to the rocking horse.", "none"),
            ("Take me to the shower.", "none"),
        ],
        "negation": [
            ("I want to sit down, but not on the couch.", "armchair"),
            ("A table, but not the coffee table.", "side table"),
            ("Storage that isn't the bookshelf.", "cabinet"),
            ("A seat for watching TV that isn't the armchair.", "sofa"),
            ("Music, but not from the television.", "piano"),
        ],
        "typo": [
            ("Go to the bookshef.", "bookshelf"),
            ("Take me to the setee.", "sofa"),
            ("Go to the pianno.", "piano"),
            ("Drive to the televison.", "tv stand"),
            ("Take me to the sidebaord.", "cabinet"),
            ("Go to the armchiar.", "armchair"),
        ],
    },
    "bedroom": {
        "paraphrase": [
            ("I'm absolutely shattered and want to crash for the night.", "bed"),
            ("My back aches; I need to be horizontal for a while.", "bed"),
            ("Time to tuck myself in under the duvet.", "bed"),
            ("I need to set my wake-up buzzer for six.", "nightstand"),
            ("It's pitch black in here.", "lamp"),
            ("Where's my winter coat hanging?", "wardrobe"),
            ("I need to pick an outfit for the wedding.", "wardrobe"),
            ("Hang up this suit for me.", "wardrobe"),
            ("The kids want a fairy tale before they doze off.", "bookshelf"),
            ("Where's my copy of Pride and Prejudice?", "bookshelf"),
            ("My thesis deadline is on Friday and I need to crack on.", "desk"),
            ("Where can I sort out my tax return?", "desk"),
            ("I need to revise for my exams.", "desk"),
            ("I'd like to take a seat for a minute.", "chair"),
            ("I need a fresh pair of knickers.", "dresser"),
            ("Where are my tights kept?", "dresser"),
            ("These sweaty gym shorts need to go somewhere before they stink the room out.", "laundry basket"),
            ("Where does the muddy rugby kit go?", "laundry basket"),
        ],
        "synonym": [
            ("Take me to the cot.", "bed"),
            ("Go to the divan.", "bed"),
            ("Go to the tallboy.", "dresser"),
            ("Drive to the swivel seat.", "chair"),
            ("Take me to the almirah.", "wardrobe"),
            ("Go to the hanging cupboard.", "wardrobe"),
            ("Go over to the shelves.", "bookshelf"),
            ("Take me to the escritoire.", "desk"),
            ("Go to the little cabinet by the pillows.", "nightstand"),
        ],
        "absent": [
            ("Take me to the fridge.", "none"),
            ("Go to the rowing machine.", "none"),
            ("Where's the sauna?", "none"),
            ("Drive to the piano.", "none"),
            ("Head for the garden shed.", "none"),
            ("Take me to the kitchen sink.", "none"),
            ("Go to the cooker.", "none"),
        ],
        "negation": [
            ("Somewhere to sit that isn't the bed.", "chair"),
            ("A table that isn't the desk.", "nightstand"),
            ("I need a clean shirt, but not from the chest of drawers.", "wardrobe"),
            ("Go to the storage that isn't for clothes.", "bookshelf"),
            ("Take me to the furniture for working at, not the chair.", "desk"),
        ],
        "typo": [
            ("Go to the wadrobe.", "wardrobe"),
            ("Take me to the matress.", "bed"),
            ("Go to the nighstand.", "nightstand"),
            ("Take me to the dreser.", "dresser"),
            ("Drive to the bookshlef.", "bookshelf"),
            ("Go to the hampper.", "laundry basket"),
        ],
    },
    "bathroom": {
        "paraphrase": [
            ("I want a long lazy wallow in hot water with some salts.", "bathtub"),
            ("My muscles ache after the marathon; I want to lie in warm water for an hour.", "bathtub"),
            ("I need to spit out this mouthful of Listerine.", "sink"),
            ("I want to shave before the interview.", "sink"),
            ("I'm desperate for a wee.", "toilet"),
            ("Where can I spend a penny?", "toilet"),
            ("My toddler needs a poo, quick!", "toilet"),
            ("Where can I hang this damp bath sheet so it's warm by the morning?", "towel rail"),
            ("I've got ten minutes to freshen up before work, no time for a soak.", "shower"),
            ("I want to stand under a hot spray and get this mud off.", "shower"),
            ("These muddy football shirts need a spin at forty degrees.", "washing machine"),
            ("Can you put my bedsheets on a hot cycle?", "washing machine"),
            ("I need a fresh flannel from wherever the ironed stuff is kept.", "linen cupboard"),
            ("Where do we keep the fresh pillowcases and duvet covers?", "linen cupboard"),
            ("I've got a splitting headache, where's the paracetamol?", "medicine cabinet"),
            ("I cut my finger and need a bandage.", "medicine cabinet"),
            ("This empty shampoo bottle needs getting rid of.", "pedal bin"),
            ("I've got a used cotton bud to dispose of.", "pedal bin"),
            ("My knees are killing me, I need to perch for a minute.", "stool"),
        ],
        "synonym": [
            ("Where's the loo?", "toilet"),
            ("Take me to the john.", "toilet"),
            ("Go to the porcelain throne.", "toilet"),
            ("Take me to the Jacuzzi.", "bathtub"),
            ("Go to the claw-foot.", "bathtub"),
            ("Go to the vanity.", "sink"),
            ("Take me to the hot press.", "linen cupboard"),
            ("Drive to the trash can.", "pedal bin"),
            ("Go to the little three-legged thing you perch on.", "stool"),
        ],
        "absent": [
            ("Where's the dining table?", "none"),
            ("Go to the television.", "none"),
            ("Take me to the printer.", "none"),
            ("Head for the dog basket.", "none"),
            ("Where is the sofa?", "none"),
            ("Go to the vegetable patch.", "none"),
            ("Drive to the bookcase.", "none"),
        ],
        "negation": [
            ("I want to wash standing up, not in the bath.", "shower"),
            ("Somewhere to sit that isn't the toilet.", "stool"),
            ("Storage, but not the medicine cabinet.", "linen cupboard"),
            ("Not the bathtub and not the shower; I only need to clean my hands.", "sink"),
            ("Something to sit on that isn't the stool.", "toilet"),
        ],
        "typo": [
            ("Go to the toliet.", "toilet"),
            ("Take me to the bathtup.", "bathtub"),
            ("Go to the showr.", "shower"),
            ("Drive to the washing machien.", "washing machine"),
            ("Take me to the first aid cabnet.", "medicine cabinet"),
            ("Go to the towl rail.", "towel rail"),
        ],
    },
}

HEADER = """\
# Out-of-vocabulary instructions ({split} set; issue 21): what a person who never read the scene
# files says. Written by hand, then split by scripts/split_oov.py (edit the cases there, never
# here): for every (scene, kind) group a fixed-seed shuffle, random.Random("{seed}:<scene>:<kind>"),
# puts round({share} n) cases in dev and the rest in test. Tune on dev; run test once.
#
# kind       the rule (tests/bench/test_oov_instructions.py enforces the mechanical part)
# paraphrase a need or situation in the person's words; no content word (stemmed) in common
#            with the target's name, aliases or uses; the target is the one best object
# synonym    the object by a word that is no name or alias of any object of the scene, and no
#            content word of the target's name, aliases or uses
# absent     an object that is not in the room (and no synonym of one that is); target "none";
#            no name or alias of any object of the scene
# negation   a need or place with an exclusion that leaves one object (scene words allowed)
# typo       a name or alias of the target misspelt by 1 or 2 edits
# target     the scene object's exact `name`, or "none" for kind = "absent"
"""


def split() -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {"dev": [], "test": []}
    for scene, kinds in CASES.items():
        for kind in KIND_ORDER:
            group = list(kinds[kind])
            random.Random(f"{SEED}:{scene}:{kind}").shuffle(group)
            n_dev = round(DEV_SHARE * len(group))
            for k, (text, target) in enumerate(group):
                out["dev" if k < n_dev else "test"].append(
                    {"scene": scene, "kind": kind, "text": text, "target": target})
    return out


def _q(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for name, cases in split().items():
        counts: dict[tuple[str, str], int] = defaultdict(int)
        for c in cases:
            counts[c["scene"], c["kind"]] += 1
        lines = [HEADER.format(split=name, seed=SEED, share=DEV_SHARE).rstrip("\n"),
                 f"# {len(cases)} cases: " + "; ".join(
                     f"{scene} " + " ".join(f"{kind} {counts[scene, kind]}" for kind in KIND_ORDER)
                     for scene in CASES), ""]
        for c in cases:
            lines += ["[[cases]]"] + [f"{key} = {_q(c[key])}" for key in ("scene", "kind", "text", "target")] + [""]
        (folder / f"{name}.toml").write_text("\n".join(lines), encoding="utf-8")
        print(f"{folder / (name + '.toml')}: {len(cases)} cases")


if __name__ == "__main__":
    write(Path(__file__).resolve().parent.parent / "instructions" / "oov")
