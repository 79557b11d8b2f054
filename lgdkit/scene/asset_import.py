"""Build an asset library (``lgdkit.scene.assets``) from packaged or fetched mesh collections.

Sources (each read from a local folder; nothing is downloaded here, ``scripts/get_assets.sh`` fetches them):

- ``sweethome3d``: Debian's ``sweethome3d-furniture`` package (its ``.sh3f`` catalogues, zip files of OBJ +
  MTL + textures with a properties index giving each model's name, size in cm and rotation). CC0 and
  CC-BY 3.0 models; the household items of at most ``MAX_SIZE_M`` in ``SH3D_ITEMS`` are imported.
- ``ycb``: the YCB objects of the GitHub repository eleramp/pybullet-object-models (LGPL-2.1 repository;
  the YCB meshes themselves are CC-BY 4.0), OBJ in metres with V-HACD collision meshes. Where a texture
  image is absent from the snapshot, the object gets its real flat colour from ``YCB_ITEMS``.
- ``pybullet_data`` (library version 2): the mug, soccer ball and domino of the folder the pybullet wheel
  ships (zlib licence), ``PYBULLET_ITEMS``.
- ``robosuite`` (library version 2): the six household objects of the robosuite PyPI wheel (MIT),
  ``ROBOSUITE_ITEMS``.

- ``ycb16k`` (library version 3): the YCB objects' Google 16k scans with their photographic textures, as
  packaged by the GitHub repository elpis-lab/YCB_Dataset (MIT; the meshes CC-BY 4.0), ``YCB16K_ITEMS``, with
  the repository's convex parts (CoACD, STL) as collision shape.
- ``ocrtoc`` (library version 4): the scanned household objects of the OCRTOC challenge (``ocrtoc_materials``,
  BSD by its package.xml), as packaged for pybullet by the GitHub repository ChenEating716/pybullet-URDF-models
  (MIT), ``OCRTOC_ITEMS``, with the source's convex parts as collision shape. Where the snapshot lacks a texture
  image (its large files are absent), the object gets a flat colour from the table.

Library versions: 1 is the library the default model was trained on; 2 adds ``SH3D_ITEMS_V2`` and the
pybullet_data and robosuite sources; 3 adds ``SH3D_ITEMS_V3``, ``PYBULLET_ITEMS_V3`` and the ``ycb16k`` source;
4 adds the ``ocrtoc`` source.
A record of an earlier version is the same in a later one (ids, sizes, splits), and every category's split is
fixed by ``category_split_of`` whatever else a library holds.

Appearance is kept as colour: a model with one textured material keeps its texture and UVs; any other
model gets a small atlas of flat colours, one cell per material (its diffuse colour, times the mean of its
texture if it has one), so the whole object is one texture, as pybullet's renderers need.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np

from lgdkit.errors import DataFormatError, InputError
from lgdkit.scene.assets import ASSETS_FORMAT, INDEX_FILE, LIBRARY_VERSIONS

log = logging.getLogger(__name__)

MAX_SIZE_M = 0.27
# The thinnest side a rescaled (version 2) item keeps: a ruler or a card drawn as a 1 mm sheet is 3 mm.
MIN_THICKNESS_M = 0.003
# Density for objects whose source gives no mass (kg / m^3 of the bounding box, a light household item).
BOX_DENSITY = 250.0
ATLAS_CELL_PX = 16
TEXTURE_MAX_PX = 512
SURFACE_PX = 256
# Texture files of the Sweet Home 3D models whose names say they are a surface (tables, floors, walls).
SURFACE_WORDS = ("wood", "marble", "fabric", "floor", "tile", "stone", "leather", "carpet", "granit", "oak",
                 "pine", "walnut", "linen", "concrete", "brick", "parquet", "alder", "cherry", "beech", "slate")

# Sweet Home 3D item name -> (category, noun). Category keys the procedural library has keep its noun/split.
SH3D_ITEMS = {
    "Butter": ("butter", "butter"), "Coffee cup": ("cup", "cup"), "Plastic cup": ("cup", "cup"),
    "Cup": ("cup", "cup"), "Glass": ("glass", "glass"), "Beer glass": ("glass", "glass"),
    "Cocktail glass": ("wine_glass", "wine glass"), "Coffee mug": ("mug", "mug"), "Scissors": ("scissors", "scissors"),
    "Comb": ("comb", "comb"), "Cosmetics pot": ("jar", "jar"), "Baby bottle": ("baby_bottle", "baby bottle"),
    "Milk": ("milk_carton", "milk carton"), "Text marker": ("marker", "marker"),
    "Yogurt bottle": ("bottle", "bottle"), "Flacon": ("perfume", "perfume bottle"),
    "Headphones": ("headphones", "headphones"), "Apple iPhone": ("phone", "phone"), "Mobile phone": ("phone", "phone"),
    "Wireless phone": ("phone", "phone"), "Phone": ("phone", "phone"), "Basketball": ("ball", "ball"),
    "Soccer ball": ("ball", "ball"), "Bread": ("bread", "bread"), "Cactus": ("plant", "potted plant"),
    "Succulent plant": ("plant", "potted plant"), "Cup cake": ("cupcake", "cupcake"), "Hot dog": ("hot_dog", "hot dog"),
    "Wood toy": ("toy", "wooden toy"), "Biplane": ("toy_plane", "toy plane"), "Car model": ("toy_car", "toy car"),
    "Beer bottle": ("bottle", "bottle"), "Wine bottle": ("bottle", "bottle"), "Bottle": ("bottle", "bottle"),
    "Medicine bottle": ("pill_bottle", "pill bottle"), "Clock": ("clock", "alarm clock"), "Fork": ("fork", "fork"),
    "Kitchen knife": ("knife", "knife"), "Knife": ("knife", "knife"), "Lip stick": ("lipstick", "lipstick"),
    "Spoon": ("spoon", "spoon"), "Rubik's cube": ("puzzle_cube", "puzzle cube"),
    "Coffee press": ("coffee_press", "coffee press"), "Espresso kettle": ("kettle", "espresso pot"),
    "Hamburger": ("hamburger", "hamburger"), "Sunglasses": ("glasses", "glasses"), "Glasses": ("glasses", "glasses"),
    "Table tennis bat": ("paddle", "ping-pong paddle"), "Salt shaker": ("salt_shaker", "salt shaker"),
    "Spray bottle": ("spray_bottle", "spray bottle"), "Ashtray": ("ashtray", "ashtray"),
    "Hashtray": ("ashtray", "ashtray"),
    "Oval plate": ("plate", "plate"), "Plate": ("plate", "plate"), "Flashlight": ("flashlight", "flashlight"),
    "Tape measure": ("tape_measure", "tape measure"), "Stapler": ("stapler", "stapler"), "Pottery": ("pot", "pot"),
    "Pencil": ("pencil", "pencil"), "Candle": ("candle", "candle"), "Brush": ("hairbrush", "hairbrush"),
    "Sponge": ("sponge", "sponge"), "Soap": ("soap_bottle", "soap bottle"), "Creamer": ("jug", "jug"),
    "Medicine box": ("box", "box"), "Penbox": ("pen_holder", "pen holder"), "Sugar": ("box", "box"),
    "Teapot": ("teapot", "teapot"), "Camera": ("camera", "camera"), "Reflex camera": ("camera", "camera"),
    "Squeezer": ("juicer", "lemon squeezer"), "Tablet": ("tablet", "tablet"), "Watch": ("watch", "watch"),
    "Tape": ("tape_dispenser", "tape dispenser"), "Drill": ("drill", "power drill"),
    "Screwdriver": ("screwdriver", "screwdriver"), "Keys": ("keys", "keys"),
    "TV remote control": ("remote", "remote control"), "Joystick": ("gamepad", "game controller"),
    "French fries": ("fries", "french fries"), "Doll": ("doll", "doll"), "Book": ("book", "book"),
    "Handbag": ("handbag", "handbag"), "Thermometer": ("thermometer", "thermometer"),
    "Electronic scale": ("scale", "kitchen scale"), "Deer": ("toy_deer", "toy deer"),
}

# YCB folder -> (category, noun, mass kg, flat colour RGB 0..1 used where the texture image is absent).
YCB_ITEMS = {
    "YcbBanana": ("banana", "banana", 0.066, (0.93, 0.80, 0.20)),
    "YcbChipsCan": ("can", "can", 0.205, (0.75, 0.15, 0.12)),
    "YcbCrackerBox": ("box", "box", 0.411, (0.80, 0.15, 0.10)),
    "YcbFoamBrick": ("brick", "foam brick", 0.028, (0.80, 0.20, 0.15)),
    "YcbGelatinBox": ("box", "box", 0.097, (0.80, 0.15, 0.15)),
    "YcbHammer": ("hammer", "hammer", 0.665, (0.45, 0.35, 0.25)),
    "YcbMasterChefCan": ("can", "can", 0.414, (0.15, 0.30, 0.65)),
    "YcbMediumClamp": ("clamp", "clamp", 0.059, (0.90, 0.55, 0.10)),
    "YcbMustardBottle": ("bottle", "bottle", 0.603, (0.95, 0.80, 0.10)),
    "YcbPear": ("pear", "pear", 0.049, (0.65, 0.75, 0.20)),
    "YcbPottedMeatCan": ("can", "can", 0.370, (0.20, 0.35, 0.70)),
    "YcbPowerDrill": ("drill", "power drill", 0.895, (0.10, 0.45, 0.65)),
    "YcbScissors": ("scissors", "scissors", 0.082, (0.15, 0.35, 0.75)),
    "YcbStrawberry": ("strawberry", "strawberry", 0.018, (0.80, 0.10, 0.10)),
    "YcbTennisBall": ("ball", "ball", 0.058, (0.80, 0.90, 0.20)),
    "YcbTomatoSoupCan": ("can", "can", 0.349, (0.80, 0.15, 0.12)),
}

# Library version 2 (``--library-version 2``, issue 15): further household items of the same catalogues,
# keyed by the catalogue's model path (several items share a name). Version 1 left them out because they
# were not in ``SH3D_ITEMS`` or were larger than ``MAX_SIZE_M`` as catalogued (display-size models: a 45 cm
# bowl, a 60 cm pair of pliers). Each is scaled uniformly (its catalogue proportions kept) to the real
# longest side given here (m, at most ``MAX_SIZE_M``: kitchen tools of 30-35 cm are shortened to that).
SH3D_ITEMS_V2 = {
    "blendswap-cc-0/housePuzzle/housePuzzle.obj": ("jigsaw_puzzle", "jigsaw puzzle", 0.155),
    "blendswap-cc-0/ruler/ruler.obj": ("ruler", "ruler", 0.25),
    "blendswap-cc-0/speaker2/speaker2.obj": ("speaker", "loudspeaker", 0.22),
    "blendswap-cc-0/speaker3/speaker3.obj": ("speaker", "loudspeaker", 0.26),
    "blendswap-cc-0/tableFan/tableFan.obj": ("fan", "desk fan", 0.26),
    "blendswap-cc-0/teddyBear/teddyBear.obj": ("teddy_bear", "teddy bear", 0.25),
    "blendswap-cc-0/littlePlant/littlePlant.obj": ("plant", "potted plant", 0.2),
    "blendswap-cc-0/kalender/kalender.obj": ("calendar", "desk calendar", 0.12),
    "blendswap-cc-0/numberLock/numberLock.obj": ("padlock", "combination lock", 0.07),
    "blendswap-cc-0/slippers/slippers.obj": ("slippers", "slippers", 0.26),
    "blendswap-cc-0/cardGame/cardGame.obj": ("playing_cards", "playing cards", 0.2),
    "blendswap-cc-0/bootie/bootie.obj": ("shoe", "shoe", 0.25),
    "blendswap-cc-0/JapaneseLantern/JapaneseLantern.obj": ("lantern", "lantern", 0.25),
    "blendswap-cc-by/boiler/boiler.obj": ("electric_kettle", "electric kettle", 0.22),
    "blendswap-cc-by/choppingBoard/choppingBoard.obj": ("cutting_board", "cutting board", 0.27),
    "blendswap-cc-by/gift/gift.obj": ("gift_box", "gift box", 0.16),
    "blendswap-cc-by/largePan/largePan.obj": ("saucepan", "saucepan", 0.25),
    "blendswap-cc-by/radio/radio.obj": ("radio", "radio", 0.22),
    "blendswap-cc-by/kitchenScale/kitchenScale.obj": ("scale", "kitchen scale", 0.22),
    "blendswap-cc-by/toyTrain/toyTrain.obj": ("toy_train", "toy train", 0.25),
    "blendswap-cc-by/xylophone/xylophone.obj": ("xylophone", "xylophone", 0.25),
    "blendswap-cc-by/campingLamp/campingLamp.obj": ("lantern", "lantern", 0.24),
    "katorlegaz/bowl/bowl.obj": ("bowl", "bowl", 0.18),
    "katorlegaz/newspaper/newspaper.obj": ("newspaper", "newspaper", 0.27),
    "scopia/bowl/bowl.obj": ("bowl", "bowl", 0.16),
    "scopia/bowlWithSalad/bowlWithSalad.obj": ("bowl", "bowl", 0.2),
    "scopia/bowlWithFruits/bowlWithFruits.obj": ("fruit_bowl", "fruit bowl", 0.26),
    "scopia/old_jar/old_jar.obj": ("jar", "jar", 0.2),
    "scopia/sushi_tray/sushi_tray.obj": ("sushi", "sushi", 0.22),
    "scopia/kitchen_tool1/kitchen_tool1.obj": ("serving_spoon", "serving spoon", 0.27),
    "scopia/kitchen_tool2/kitchen_tool2.obj": ("skimmer", "skimmer", 0.27),
    "scopia/kitchen_tool3/kitchen_tool3.obj": ("spatula", "spatula", 0.27),
    "scopia/kitchen_tool4/kitchen_tool4.obj": ("pasta_server", "pasta server", 0.27),
    "scopia/tray/tray.obj": ("tray", "tray", 0.27),
    "scopia/vase1/vase1.obj": ("vase", "vase", 0.22),
    "scopia/vase2/vase2.obj": ("vase", "vase", 0.2),
    "scopia/vase3/vase3.obj": ("vase", "vase", 0.26),
    "scopia/jar/jar.obj": ("vase", "vase", 0.24),
    "scopia/apples/apples.obj": ("apples", "apples", 0.2),
    "scopia/bandeja/bandeja.obj": ("letter_tray", "letter tray", 0.27),
    "scopia/com_bath3_toalla/com_bath3_toalla.obj": ("towel", "towel", 0.18),
    "scopia/frame1/frame1.obj": ("picture_frame", "picture frame", 0.18),
    "scopia/frame2/frame2.obj": ("picture_frame", "picture frame", 0.18),
    "scopia/birthday_cake/birthday_cake.obj": ("cake", "cake", 0.22),
    "scopia/sneakers/sneakers.obj": ("shoe", "shoe", 0.27),
    "scopia/woman_shoes/woman_shoes.obj": ("shoe", "shoe", 0.24),
    "scopia/mocassin/mocassin.obj": ("shoe", "shoe", 0.26),
    "scopia/bonsai-tree/bonsai-tree.obj": ("bonsai", "bonsai", 0.25),
    "scopia/roasted-chicken/roasted-chicken.obj": ("roast_chicken", "roast chicken", 0.25),
    "scopia/video-projector/video-projector.obj": ("projector", "projector", 0.27),
    "scopia/casquette/casquette.obj": ("cap", "cap", 0.26),
    "scopia/chapeau/chapeau.obj": ("hat", "hat", 0.27),
    "scopia/casque/casque.obj": ("helmet", "helmet", 0.27),
    "scopia/bague/bague.obj": ("ring", "ring", 0.024),
    "scopia/marteau/marteau.obj": ("hammer", "hammer", 0.27),
    "scopia/gant-textured/gant-textured.obj": ("glove", "glove", 0.24),
    "scopia/smoke-detector/smoke-detector.obj": ("smoke_detector", "smoke detector", 0.1),
    "scopia/pince-coupante/pince-coupante.obj": ("pliers", "pliers", 0.2),
    "scopia/kitchenKnifeStandSet/kitchenKnifeStandSet.obj": ("knife_block", "knife block", 0.25),
    "scopia/paperTowelHolder/paperTowelHolder.obj": ("paper_towel", "paper towel roll", 0.27),
    "scopia/sandwichMaker/sandwichMaker.obj": ("sandwich_maker", "sandwich maker", 0.25),
    "scopia/spiceTower/spiceTower.obj": ("spice_rack", "spice rack", 0.25),
    "scopia/steak/steak.obj": ("steak", "steak", 0.2),
    "scopia/toaster/toaster.obj": ("toaster", "toaster", 0.27),
    # animal models as figurines, like version 1's toy deer
    "blendswap-cc-0/chicken/chicken.obj": ("toy_chicken", "toy chicken", 0.2),
    "scopia/cat/cat.obj": ("toy_cat", "toy cat", 0.2),
    "scopia/rabbit/rabbit.obj": ("toy_rabbit", "toy rabbit", 0.2),
    "blendswap-cc-by/luckyBamboo/luckyBamboo.obj": ("plant", "potted plant", 0.25),
    "blendswap-cc-by/chessboard/chessboard.obj": ("chessboard", "chessboard", 0.27),
    "scopia/chaussette/chaussette.obj": ("socks", "socks", 0.25),
    "scopia/meuleuse-electrique/meuleuse-electrique.obj": ("angle_grinder", "angle grinder", 0.27),
    "scopia/playstation4/playstation4.obj": ("game_console", "game console", 0.27),
}

# Version 2: pybullet_data (shipped in the pybullet wheel) file -> (category, noun, real longest side m,
# mass kg, flat colour RGB 0..1 where the mesh has no texture, collision file or None for V-HACD).
PYBULLET_ITEMS = {
    "objects/mug.obj": ("mug", "mug", 0.12, 0.3, (1.0, 0.2, 0.2), "objects/mug_col.obj"),
    "soccerball.obj": ("ball", "ball", 0.16, 0.25, None, None),
    "domino/domino.obj": ("domino", "domino", 0.05, 0.01, None, None),
}

# Version 2: robosuite's objects (the PyPI wheel's robosuite/models/assets/objects/meshes/<name>.obj, in
# metres, textured through their MTL) -> (category, noun, real longest side m, mass kg).
ROBOSUITE_ITEMS = {
    "bottle": ("bottle", "bottle", 0.2, 0.5),
    "bread": ("bread", "bread", 0.12, 0.06),
    "can": ("soda_can", "soda can", 0.122, 0.37),
    "cereal": ("cereal_box", "cereal box", 0.26, 0.4),
    "lemon": ("lemon", "lemon", 0.07, 0.1),
    "milk": ("milk_carton", "milk carton", 0.19, 1.05),
}

# Library version 3 (issue 15): more catalogue items at real size (as ``SH3D_ITEMS_V2``; a 30 cm wine bottle
# or toilet brush is shortened to ``MAX_SIZE_M``, a banknote keeps ``MIN_THICKNESS_M``).
SH3D_ITEMS_V3 = {  # (category, noun, real longest side m, real mass kg)
    "katorlegaz/spray-bottle/spray-bottle.obj": ("spray_bottle", "spray bottle", 0.27, 0.5),
    "katorlegaz/oil-servers/oil-servers.obj": ("cruet", "oil and vinegar set", 0.25, 0.45),
    "katorlegaz/red-wine-bottle-01/red-wine-bottle-01.obj": ("bottle", "bottle", 0.27, 1.2),
    "scopia/wine_bottle/wine_bottle.obj": ("bottle", "bottle", 0.27, 1.2),
    "blendswap-cc-by/utensilsPot/utensilsPot.obj": ("utensil_holder", "utensil holder", 0.27, 0.5),
    "blendswap-cc-by/book/book.obj": ("book", "book", 0.26, 0.5),
    "blendswap-cc-0/toiletBrush/toiletBrush.obj": ("toilet_brush", "toilet brush", 0.27, 0.3),
    "blendswap-cc-0/dustbin/dustbin.obj": ("wastebasket", "wastebasket", 0.27, 0.3),
    "scopia/CCTV/CCTV.obj": ("security_camera", "security camera", 0.14, 0.3),
    "scopia/mp3_base_for_ipad/mp3_base_for_ipad.obj": ("speaker_dock", "speaker dock", 0.26, 0.8),
    "scopia/billet-10-euros/billet-10-euros.obj": ("banknote", "banknote", 0.127, 0.001),
    "scopia/billet-20-euros/billet-20-euros.obj": ("banknote", "banknote", 0.133, 0.001),
    "scopia/billet-50-euros/billet-50-euros.obj": ("banknote", "banknote", 0.14, 0.001),
}

# Library version 5 (issue 15): the real mass (kg) of a household object of each kind, for the Sweet Home 3D
# items whose catalogue gives none (versions 1-4 take ``BOX_DENSITY`` x their bounding box, which made a cap,
# a hat or a teddy bear 1.5 kg and a pair of headphones 0.8 kg, heavier than the sim gripper's 10 N can hold).
# Typical retail figures for the kind at a table-top size; food and drink as sold (a milk carton full), other
# containers empty.
SH3D_MASS_KG = {
    "angle_grinder": 1.8, "apples": 0.8, "ashtray": 0.2, "baby_bottle": 0.1, "ball": 0.5, "bonsai": 1.2,
    "book": 0.5, "bottle": 0.3, "bowl": 0.35, "box": 0.2, "bread": 0.4, "butter": 0.25, "cake": 1.0,
    "calendar": 0.2, "camera": 0.45, "candle": 0.5, "cap": 0.1, "chessboard": 0.8, "clock": 0.2,
    "coffee_press": 0.6, "comb": 0.02, "cup": 0.2, "cupcake": 0.06, "cutting_board": 0.6, "doll": 0.3,
    "drill": 1.3, "electric_kettle": 1.1, "fan": 1.2, "flashlight": 0.15, "fork": 0.04, "fries": 0.15,
    "fruit_bowl": 1.2, "game_console": 2.0, "gamepad": 0.2, "gift_box": 0.4, "glass": 0.25, "glasses": 0.03,
    "glove": 0.05, "hairbrush": 0.08, "hamburger": 0.25, "hammer": 0.5, "handbag": 0.6, "hat": 0.15,
    "headphones": 0.25, "helmet": 0.4, "hot_dog": 0.12, "jar": 0.4, "jigsaw_puzzle": 0.1, "jug": 0.3,
    "juicer": 0.3, "kettle": 0.5, "keys": 0.08, "knife": 0.1, "knife_block": 1.5, "lantern": 0.4,
    "letter_tray": 0.4, "lipstick": 0.02, "marker": 0.02, "milk_carton": 1.0, "mug": 0.33, "newspaper": 0.2,
    "paddle": 0.17, "padlock": 0.1, "paper_towel": 0.5, "pasta_server": 0.05, "pen_holder": 0.2,
    "pencil": 0.01, "perfume": 0.15, "phone": 0.2, "picture_frame": 0.4, "pill_bottle": 0.05, "plant": 0.8,
    "plate": 0.4, "playing_cards": 0.1, "pliers": 0.15, "pot": 0.4, "projector": 2.5, "puzzle_cube": 0.1,
    "radio": 1.0, "remote": 0.1, "ring": 0.01, "roast_chicken": 1.5, "ruler": 0.03, "salt_shaker": 0.1,
    "sandwich_maker": 1.5, "saucepan": 1.2, "scale": 0.6, "scissors": 0.08, "screwdriver": 0.1,
    "serving_spoon": 0.08, "shoe": 0.4, "skimmer": 0.1, "slippers": 0.3, "smoke_detector": 0.15,
    "soap_bottle": 0.4, "socks": 0.06, "spatula": 0.06, "speaker": 0.8, "spice_rack": 1.0, "sponge": 0.03,
    "spoon": 0.04, "spray_bottle": 0.5, "stapler": 0.2, "steak": 0.3, "sushi": 0.4, "tablet": 0.5,
    "tape_dispenser": 0.3, "tape_measure": 0.2, "teapot": 0.8, "teddy_bear": 0.3, "thermometer": 0.1,
    "toaster": 1.5, "towel": 0.2, "toy": 0.1, "toy_car": 0.3, "toy_cat": 0.2, "toy_chicken": 0.2,
    "toy_deer": 0.15, "toy_plane": 0.15, "toy_rabbit": 0.2, "toy_train": 0.3, "tray": 0.5, "vase": 1.0,
    "watch": 0.05, "wine_glass": 0.2, "xylophone": 0.4,
}

# Version 3: further pybullet_data objects (as ``PYBULLET_ITEMS``; the procedural library's duck, jenga block
# and lego brick categories, so their nouns and splits).
PYBULLET_ITEMS_V3 = {
    "duck.obj": ("duck", "toy duck", 0.1, 0.05, None, "duck_vhacd.obj"),
    "jenga/jenga.obj": ("jenga_block", "wooden block", 0.075, 0.015, None, None),
    "lego/lego.obj": ("lego_brick", "lego brick", 0.032, 0.003, (0.85, 0.1, 0.1), "lego/lego_vhacd.obj"),
}

# Version 3: the YCB objects' Google 16k scans of elpis-lab/YCB_Dataset (folder below its ``ycb``: textured.obj,
# texture_map.png, textured_coacd_<k>.stl) -> (category, noun, mass kg from the YCB object list). Real size as
# scanned (metres). Left out: sets and parts that are not one object (a_colored_wood_blocks, a_marbles, the toy
# airplane's parts b-e) and the nine-hole peg test board. ``YCB16K_RESCANS`` are the 15 objects version 1 has
# from eleramp/pybullet-object-models in flat colours: here the same objects with their photographic textures
# (another mesh of one physical object, not another object: docs/formats.md counts them apart).
YCB16K_RESCANS = {
    "banana": ("banana", "banana", 0.066), "cracker_box": ("box", "box", 0.411),
    "foam_brick": ("brick", "foam brick", 0.028), "gelatin_box": ("box", "box", 0.097),
    "hammer": ("hammer", "hammer", 0.665), "master_chef_can": ("can", "can", 0.414),
    "medium_clamp": ("clamp", "clamp", 0.059), "mustard_bottle": ("bottle", "bottle", 0.603),
    "pear": ("pear", "pear", 0.049), "potted_meat_can": ("can", "can", 0.370),
    "power_drill": ("drill", "power drill", 0.895), "scissors": ("scissors", "scissors", 0.082),
    "strawberry": ("strawberry", "strawberry", 0.018), "tennis_ball": ("ball", "ball", 0.058),
    "tomato_soup_can": ("can", "can", 0.349),
}
YCB16K_ITEMS = {
    **YCB16K_RESCANS,
    **{f"{k}_cups": ("cup", "cup", m) for k, m in zip("abcdefghij", (0.013, 0.014, 0.017, 0.019, 0.021, 0.026,
                                                                      0.028, 0.031, 0.035, 0.038))},
    **{f"{k}_lego_duplo": ("lego_brick", "lego brick", m) for k, m in zip("abcdefg", (0.0372,) * 6 + (0.1488,))},
    "a_toy_airplane": ("toy_plane", "toy plane", 0.114),
    "b_colored_wood_blocks": ("toy_block", "toy block", 0.0108),
    "b_marbles": ("marble", "marble", 0.005),
    "adjustable_wrench": ("wrench", "wrench", 0.252),
    "apple": ("apple", "apple", 0.068),
    "baseball": ("baseball", "baseball", 0.138),
    "bleach_cleanser": ("detergent_bottle", "bleach bottle", 1.131),
    "bowl": ("bowl", "bowl", 0.147),
    "chain": ("chain", "chain", 0.1),
    "dice": ("dice", "dice", 0.0052),
    "extra_large_clamp": ("clamp", "clamp", 0.202),
    "large_clamp": ("clamp", "clamp", 0.125),
    "flat_screwdriver": ("screwdriver", "screwdriver", 0.0984),
    "phillips_screwdriver": ("screwdriver", "screwdriver", 0.097),
    "fork": ("fork", "fork", 0.034),
    "knife": ("knife", "knife", 0.031),
    "spoon": ("spoon", "spoon", 0.03),
    "spatula": ("spatula", "spatula", 0.0515),
    "golf_ball": ("golf_ball", "golf ball", 0.046),
    "mini_soccer_ball": ("ball", "ball", 0.123),
    "racquetball": ("ball", "ball", 0.041),
    "softball": ("softball", "softball", 0.191),
    "large_marker": ("marker", "marker", 0.0158),
    "lemon": ("lemon", "lemon", 0.029),
    "orange": ("orange", "orange", 0.047),
    "peach": ("peach", "peach", 0.033),
    "plum": ("plum", "plum", 0.025),
    "mug": ("mug", "mug", 0.118),
    "padlock": ("lock", "padlock", 0.208),
    "pitcher_base": ("pitcher", "pitcher", 0.178),
    "plate": ("plate", "plate", 0.279),
    "pudding_box": ("box", "box", 0.187),
    "sugar_box": ("box", "box", 0.514),
    "tuna_fish_can": ("can", "can", 0.171),
    "rubiks_cube": ("puzzle_cube", "puzzle cube", 0.094),
    "skillet_lid": ("pan_lid", "pan lid", 0.652),
    "sponge": ("sponge", "sponge", 0.0062),
    "windex_bottle": ("spray_bottle", "spray bottle", 1.022),
    "wood_block": ("wood_block", "block of wood", 0.729),
}

YCB16K_LICENCE = ("YCB object and model set (Calli et al. 2015; https://www.ycbbenchmarks.com/), Google 16k scans "
                  "and textures under CC BY 4.0, as packaged by github.com/elpis-lab/YCB_Dataset (commit "
                  "b7d8884aff05a801df77486fbc87ebdc7716b309; textures resized to 1024 px, convex parts by CoACD; "
                  "repository licence MIT, Copyright (c) 2025 Elpis Lab).\n")

# Library version 4: the OCRTOC objects of ChenEating716/pybullet-URDF-models (folder below its
# ``urdf_models/models``: textured.obj, its MTL and texture image, collision.obj of convex parts) -> (category,
# noun, mass kg, flat colour RGB 0..1 used where the snapshot lacks the texture image). Real size as scanned
# (metres, z up); a scan longer than ``MAX_SIZE_M`` is scaled down to it. The source's masses are all 0.1 kg
# placeholders: these are the YCB list's where the object is a YCB one, else a real object's of that kind.
# ``OCRTOC_YCB`` are YCB objects (CC BY 4.0): all but the small clamp are objects version 3 has from YCB's own
# scans (another mesh of one physical object, counted apart in docs/formats.md).
_RED, _BLACK, _WHITE, _GREY = (0.78, 0.12, 0.10), (0.08, 0.08, 0.09), (0.92, 0.92, 0.90), (0.6, 0.6, 0.62)
OCRTOC_ITEMS = {
    "black_marker": ("marker", "marker", 0.015, _BLACK), "blue_marker": ("marker", "marker", 0.015, (0.1, 0.2, 0.7)),
    "red_marker": ("marker", "marker", 0.015, _RED), "large_marker": ("marker", "marker", 0.016, _BLACK),
    "small_marker": ("marker", "marker", 0.01, _BLACK),
    "bleach_cleanser": ("detergent_bottle", "bleach bottle", 1.131, _WHITE),
    "blue_moon": ("laundry_detergent", "detergent bottle", 1.0, (0.8, 0.15, 0.15)),
    "blue_cup": ("cup", "cup", 0.15, (0.3, 0.45, 0.7)), "green_cup": ("cup", "cup", 0.15, (0.3, 0.6, 0.3)),
    "orange_cup": ("cup", "cup", 0.15, (0.95, 0.55, 0.15)), "yellow_cup": ("cup", "cup", 0.15, (0.95, 0.85, 0.2)),
    "mug": ("mug", "mug", 0.118, _RED),
    "blue_plate": ("plate", "plate", 0.3, (0.25, 0.35, 0.7)), "grey_plate": ("plate", "plate", 0.3, _GREY),
    "plate": ("plate", "plate", 0.279, _RED), "doraemon_plate": ("plate", "plate", 0.2, (0.3, 0.6, 0.9)),
    **{f"round_plate_{k}": ("plate", "plate", 0.2, c) for k, c in
       zip((1, 2, 3, 4), (_WHITE, (0.85, 0.8, 0.65), (0.35, 0.55, 0.75), (0.55, 0.7, 0.45)))},
    **{f"square_plate_{k}": ("plate", "plate", 0.2, c) for k, c in
       zip((1, 2, 3, 4), (_WHITE, (0.2, 0.2, 0.22), (0.75, 0.35, 0.3), (0.4, 0.5, 0.7)))},
    "bowl": ("bowl", "bowl", 0.147, _RED), "doraemon_bowl": ("bowl", "bowl", 0.15, (0.3, 0.6, 0.9)),
    "green_bowl": ("bowl", "bowl", 0.15, (0.3, 0.6, 0.3)), "yellow_bowl": ("bowl", "bowl", 0.15, (0.95, 0.85, 0.2)),
    **{f"book_{k}": ("book", "book", 0.45, c) for k, c in
       zip(range(1, 7), ((0.2, 0.3, 0.6), (0.7, 0.2, 0.15), (0.9, 0.85, 0.7), (0.15, 0.45, 0.3),
                         (0.85, 0.6, 0.2), (0.3, 0.3, 0.32)))},
    **{f"book_holder_{k}": ("book_stand", "book stand", 0.3, c) for k, c in
       zip((1, 2, 3), (_GREY, _GREY, (0.55, 0.4, 0.25)))},
    "clear_box_2": ("storage_box", "plastic box", 0.2, (0.85, 0.87, 0.9)),
    "conditioner": ("conditioner", "conditioner bottle", 0.4, _WHITE),
    "shampoo": ("shampoo", "shampoo bottle", 0.4, (0.85, 0.8, 0.7)),
    "correction_fluid": ("correction_fluid", "correction fluid", 0.02, _WHITE),
    "cracker_box": ("box", "box", 0.411, (0.8, 0.15, 0.1)), "gelatin_box": ("box", "box", 0.097, (0.8, 0.15, 0.15)),
    "pudding_box": ("box", "box", 0.187, (0.55, 0.35, 0.2)), "sugar_box": ("box", "box", 0.514, (0.95, 0.9, 0.5)),
    "extra_large_clamp": ("clamp", "clamp", 0.202, (0.9, 0.55, 0.1)),
    "large_clamp": ("clamp", "clamp", 0.125, (0.9, 0.55, 0.1)),
    "medium_clamp": ("clamp", "clamp", 0.059, (0.9, 0.55, 0.1)),
    "small_clamp": ("clamp", "clamp", 0.019, (0.9, 0.55, 0.1)),
    "flat_screwdriver": ("screwdriver", "screwdriver", 0.098, _BLACK),
    "phillips_screwdriver": ("screwdriver", "screwdriver", 0.097, _BLACK),
    "fork": ("fork", "fork", 0.034, _RED), "knife": ("knife", "knife", 0.031, _RED),
    "spoon": ("spoon", "spoon", 0.03, _RED),
    "glue_1": ("glue", "glue", 0.04, _WHITE), "glue_2": ("glue", "glue", 0.05, _WHITE),
    "lipton_tea": ("tea_box", "tea box", 0.1, (0.95, 0.8, 0.1)),
    "orion_pie": ("snack_box", "snack box", 0.2, _RED),
    "mini_claw_hammer_1": ("hammer", "hammer", 0.3, _BLACK),
    "pen_container_1": ("pen_holder", "pen holder", 0.1, (0.3, 0.3, 0.32)),
    "pitcher": ("pitcher", "pitcher", 0.178, (0.2, 0.4, 0.8)),
    "plastic_apple": ("apple", "apple", 0.068, _RED), "plastic_banana": ("banana", "banana", 0.066, (0.93, 0.8, 0.2)),
    "plastic_lemon": ("lemon", "lemon", 0.029, (0.95, 0.85, 0.2)),
    "plastic_orange": ("orange", "orange", 0.047, (0.95, 0.5, 0.1)),
    "plastic_peach": ("peach", "peach", 0.033, (0.95, 0.6, 0.4)),
    "plastic_pear": ("pear", "pear", 0.049, (0.65, 0.75, 0.2)),
    "plastic_plum": ("plum", "plum", 0.025, (0.45, 0.1, 0.3)),
    "plastic_strawberry": ("strawberry", "strawberry", 0.018, (0.8, 0.1, 0.1)),
    "plate_holder": ("dish_rack", "dish rack", 0.3, _GREY),
    "poker_1": ("playing_cards", "playing cards", 0.1, (0.85, 0.2, 0.2)),
    "potato_chip_1": ("can", "can", 0.205, _RED), "potato_chip_2": ("can", "can", 0.205, (0.2, 0.5, 0.25)),
    "power_drill": ("drill", "power drill", 0.895, (0.1, 0.45, 0.65)),
    "remote_controller_1": ("remote", "remote control", 0.1, _BLACK),
    "remote_controller_2": ("remote", "remote control", 0.12, _BLACK),
    "repellent": ("spray_can", "spray can", 0.2, (0.2, 0.5, 0.25)),
    "scissors": ("scissors", "scissors", 0.082, (0.15, 0.35, 0.75)),
    "soap": ("soap", "bar of soap", 0.1, _WHITE), "soap_dish": ("soap_dish", "soap dish", 0.1, _WHITE),
    "stapler_1": ("stapler", "stapler", 0.1, _BLACK), "stapler_2": ("stapler", "stapler", 0.06, _BLACK),
    "suger_1": ("jar", "jar", 0.2, _WHITE), "suger_2": ("jar", "jar", 0.2, _WHITE),
    "toothpaste_1": ("toothpaste", "toothpaste", 0.1, _WHITE),
}
OCRTOC_YCB = frozenset({
    "bleach_cleanser", "mug", "plate", "bowl", "cracker_box", "gelatin_box", "pudding_box", "sugar_box",
    "extra_large_clamp", "large_clamp", "medium_clamp", "small_clamp", "flat_screwdriver", "phillips_screwdriver",
    "fork", "knife", "spoon", "large_marker", "pitcher", "plastic_apple", "plastic_banana", "plastic_lemon",
    "plastic_orange", "plastic_peach", "plastic_pear", "plastic_plum", "plastic_strawberry", "power_drill",
    "scissors"})

OCRTOC_LICENCE = ("Open Cloud Robot Table Organization Challenge (OCRTOC, Liu et al. 2021, http://www.ocrtoc.org) "
                  "object models, from the ocrtoc_materials package of github.com/OCRTOC/OCRTOC_software_package "
                  "(its package.xml at commit 5a1a573: <license>BSD</license>; the YCB objects among them are CC BY "
                  "4.0, "
                  "https://www.ycbbenchmarks.com/), as packaged for pybullet by "
                  "github.com/ChenEating716/pybullet-URDF-models (commit 6428163; repository licence MIT, "
                  "Copyright (c) 2021 Chen Yiting, which claims no copyright on the model files). Textures "
                  "resized to 512 px; where the snapshot lacks a texture image, a flat colour.\n")

# A category first named in a later library version goes to the unseen split ("new") when the first byte
# of SHA-256("lgdkit-split:" + category) is below this (35 % of the byte range): deterministic, independent
# of which other categories a library holds, and never moving a category already in a split.
NEW_SPLIT_BYTE = 90

# The split of each category the procedural library does not have: about 30 % unseen, chosen to mix
# categories that look like ImageNet classes and ones that do not.
NEW_CATEGORIES = {
    "wine_glass", "comb", "headphones", "cupcake", "toy_plane", "pill_bottle", "lipstick", "coffee_press",
    "hamburger", "salt_shaker", "stapler", "hairbrush", "camera", "tape_dispenser", "remote", "doll",
    "strawberry", "clamp", "watch", "plate", "candle", "thermometer",
}


class ObjMesh:
    """A triangulated OBJ: ``v`` [N, 3], ``vt`` [M, 2], triangles of (v, vt) index corners, a material per
    triangle, and the materials' diffuse colour and texture path (from the MTL)."""

    def __init__(self, path: Path):
        path = Path(path)
        v, vt, tris, tri_uv, tri_mat = [], [], [], [], []
        mats: dict[str, dict] = {}
        current = ""
        try:
            lines = path.read_text(errors="replace").splitlines()
        except OSError as e:
            raise DataFormatError(f"cannot read mesh {path} ({e}).") from None
        for n, line in enumerate(lines, 1):
            parts = line.split()
            if not parts:
                continue
            tag = parts[0]
            try:
                if tag == "v":
                    v.append([float(x) for x in parts[1:4]])
                elif tag == "vt":
                    vt.append([float(x) for x in (parts[1:3] + ["0"])[:2]])
                elif tag == "usemtl":
                    current = parts[1] if len(parts) > 1 else ""
                elif tag == "mtllib":
                    mats.update(_read_mtl(path.parent / " ".join(parts[1:])))
                elif tag == "f":
                    corners = []
                    for c in parts[1:]:
                        idx = c.split("/")
                        vi = int(idx[0])
                        ti = int(idx[1]) if len(idx) > 1 and idx[1] else 0
                        corners.append((vi - 1 if vi > 0 else len(v) + vi,
                                        (ti - 1 if ti > 0 else len(vt) + ti) if ti else -1))
                    for k in range(1, len(corners) - 1):
                        tri = (corners[0], corners[k], corners[k + 1])
                        tris.append([c[0] for c in tri])
                        tri_uv.append([c[1] for c in tri])
                        tri_mat.append(current)
            except ValueError:
                raise DataFormatError(f"mesh {path} has a malformed {tag!r} line {n}.") from None
        if not tris:
            raise DataFormatError(f"mesh {path} has no faces.")
        self.v = np.asarray(v, np.float64)
        self.vt = np.asarray(vt, np.float64).reshape(-1, 2)
        self.tris = np.asarray(tris, np.int64)
        self.tri_uv = np.asarray(tri_uv, np.int64)
        self.tri_mat = tri_mat
        self.materials = mats
        if self.tris.min() < 0 or self.tris.max() >= len(self.v):
            raise DataFormatError(f"mesh {path} has a face index out of range.")

    def areas(self) -> np.ndarray:
        a, b, c = (self.v[self.tris[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _read_mtl(path: Path) -> dict[str, dict]:
    mats: dict[str, dict] = {}
    if not path.is_file():
        return mats
    cur = None
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "newmtl":
            cur = mats.setdefault(" ".join(parts[1:]), {"kd": (0.8, 0.8, 0.8), "map": None, "d": 1.0})
        elif cur is None:
            continue
        elif parts[0] == "Kd" and len(parts) >= 4:
            cur["kd"] = tuple(float(x) for x in parts[1:4])
        elif parts[0] == "map_Kd" and len(parts) > 1:
            tex = path.parent / parts[-1]
            cur["map"] = tex if tex.is_file() else None
        elif parts[0] == "d" and len(parts) > 1:
            cur["d"] = float(parts[1])
    return mats


def _read_rgb(path: Path) -> np.ndarray | None:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if img is None else img[:, :, ::-1]


def _material_rgb(mat: dict | None) -> np.ndarray:
    """The mean colour (0..1) of a material: diffuse colour times its texture's mean."""
    if mat is None:
        return np.array([0.7, 0.7, 0.7])
    rgb = np.asarray(mat["kd"], float)
    if mat.get("map") is not None:
        img = _read_rgb(mat["map"])
        if img is not None:
            rgb = rgb * img.reshape(-1, 3).mean(0) / 255.0 if rgb.max() > 0 else img.reshape(-1, 3).mean(0) / 255.0
    # Glass and other transparent materials render opaque here: lighten them towards white.
    d = float(mat.get("d", 1.0))
    return np.clip(rgb * d + (1.0 - d) * 0.85, 0.0, 1.0)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[:, :, ::-1])):
        raise DataFormatError(f"cannot write {path}.")


def _used_texel_rgb(mesh: ObjMesh, img: np.ndarray, samples: int = 20000) -> np.ndarray:
    """Mean colour (0..1) of the texels under a textured mesh's triangles: points drawn by area over the
    surface (a fixed seed), looked up at their interpolated UVs (OBJ's v runs bottom-up)."""
    rng = np.random.default_rng(0)
    areas = mesh.areas()
    if areas.sum() <= 0:
        return img.reshape(-1, 3).mean(0) / 255.0
    k = rng.choice(len(areas), size=samples, p=areas / areas.sum())
    r1, r2 = np.sqrt(rng.random(samples)), rng.random(samples)
    w = np.stack([1 - r1, r1 * (1 - r2), r1 * r2], 1)
    uv = (mesh.vt[mesh.tri_uv[k]] * w[:, :, None]).sum(1)
    h, wd = img.shape[:2]
    x = np.clip((uv[:, 0] % 1.0) * wd, 0, wd - 1).astype(int)
    y = np.clip((1.0 - uv[:, 1] % 1.0) * h, 0, h - 1).astype(int)
    return img[y, x].reshape(-1, 3).mean(0) / 255.0


def _normals(v: np.ndarray, tris: np.ndarray, crease_deg: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """Normals for smooth shading with hard creases: a corner takes the area-weighted normal of all faces at
    its position (vertices at one position are welded) unless that differs from its own face's by more than
    ``crease_deg`` (box edges stay sharp, cylinders turn round). Returns (normals [K, 3], corner index [T, 3])."""
    a, b, c = (v[tris[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)  # length = twice the area: area weighting for free
    unit = face / np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-12)
    _, weld = np.unique(np.round(v, 6), axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    acc = np.zeros((weld.max() + 1, 3))
    for k in range(3):
        np.add.at(acc, weld[tris[:, k]], face)
    smooth = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
    corner = np.empty(tris.shape, np.int64)
    cos_max = np.cos(np.radians(crease_deg))
    for k in range(3):
        w = weld[tris[:, k]]
        ok = (smooth[w] * unit).sum(1) > cos_max
        corner[:, k] = np.where(ok, w, len(smooth) + np.arange(len(tris)))
    return np.vstack([smooth, unit]), corner


def write_visual(mesh: ObjMesh, T: np.ndarray, out_dir: Path, flat_rgb=None,
                 used_texels: bool = False) -> tuple[np.ndarray, str]:
    """Write ``visual.obj``/``visual.mtl``/``texture.png`` of ``mesh`` transformed by ``T`` (3 x 4 affine)
    into ``out_dir``; returns (vertices [N, 3] after the transform, the colour name of the largest surface).

    ``flat_rgb`` forces one flat colour (a source whose texture is absent). ``used_texels`` names a textured
    mesh by the texels its triangles cover (area-weighted) rather than by the whole image, whose unused
    background (black in a scan's atlas) would name most scans "black"; items first imported in library
    version 3 use it, earlier records keep their colour names."""
    from lgdkit.scene.colors import nearest_color_name

    v = mesh.v @ T[:, :3].T + T[:, 3]
    names = sorted(set(mesh.tri_mat))
    areas = mesh.areas()
    single = len(names) == 1 and flat_rgb is None
    mat0 = mesh.materials.get(names[0]) if single else None
    keep_texture = single and mat0 is not None and mat0.get("map") is not None and len(mesh.vt) and \
        (mesh.tri_uv >= 0).all()
    if keep_texture:
        import cv2

        img = _read_rgb(mat0["map"])
        if img is None:
            keep_texture = False
        else:
            s = TEXTURE_MAX_PX / max(img.shape[:2])
            if s < 1:
                img = cv2.resize(img, (int(img.shape[1] * s), int(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
            _write_png(out_dir / "texture.png", img)
            uv = mesh.vt
            corner_uv = mesh.tri_uv
            per_mat_rgb = {names[0]: (_used_texel_rgb(mesh, img) if used_texels else
                                      img.reshape(-1, 3).mean(0) / 255.0)}
    if not keep_texture:
        cols = {n: (np.asarray(flat_rgb, float) if flat_rgb is not None else _material_rgb(mesh.materials.get(n)))
                for n in names}
        per_mat_rgb = cols
        grid = int(np.ceil(np.sqrt(len(names))))
        atlas = np.zeros((grid * ATLAS_CELL_PX, grid * ATLAS_CELL_PX, 3), np.uint8)
        uv = np.zeros((len(names), 2))
        for k, n in enumerate(names):
            r, c = divmod(k, grid)
            atlas[r * ATLAS_CELL_PX:(r + 1) * ATLAS_CELL_PX, c * ATLAS_CELL_PX:(c + 1) * ATLAS_CELL_PX] = \
                np.round(cols[n] * 255).astype(np.uint8)
            # OBJ's v runs bottom-up.
            uv[k] = ((c + 0.5) / grid, 1.0 - (r + 0.5) / grid)
        _write_png(out_dir / "texture.png", atlas)
        index = {n: k for k, n in enumerate(names)}
        corner_uv = np.repeat(np.array([index[m] for m in mesh.tri_mat])[:, None], 3, axis=1)
    area_of: dict[str, float] = {}
    for m, a in zip(mesh.tri_mat, areas):
        area_of[m] = area_of.get(m, 0.0) + float(a)
    main = max(area_of, key=area_of.get)
    color = nearest_color_name(np.round(np.asarray(per_mat_rgb.get(main, (0.7, 0.7, 0.7))) * 255))
    normals, corner_n = _normals(v, mesh.tris)
    lines = ["mtllib visual.mtl", "usemtl textured"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {s:.5f} {t:.5f}" for s, t in uv]
    lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in normals]
    for tri, tuv, tn in zip(mesh.tris, corner_uv, corner_n):
        lines.append("f " + " ".join(f"{vi + 1}/{ti + 1}/{ni + 1}" for vi, ti, ni in zip(tri, tuv, tn)))
    (out_dir / "visual.obj").write_text("\n".join(lines) + "\n")
    (out_dir / "visual.mtl").write_text("newmtl textured\nKa 0 0 0\nKd 1 1 1\nKs 0.2 0.2 0.2\nNs 40\n"
                                        "map_Kd texture.png\n")
    return v, color


def _write_collision(visual_obj: Path, out: Path, given: ObjMesh | None, T: np.ndarray) -> None:
    """``collision.obj``: the source's own convex parts when it has them, else V-HACD of the visual mesh."""
    if given is not None:
        v = given.v @ T[:, :3].T + T[:, 3]
        lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
        lines += ["f " + " ".join(str(i + 1) for i in tri) for tri in given.tris]
        out.write_text("\n".join(lines) + "\n")
        return
    from lgdkit.bullet import new_client, quiet_fds

    client = new_client()
    try:
        with quiet_fds():  # V-HACD prints its whole log on stdout and stderr
            client.vhacd(str(visual_obj), str(out), str(out.with_suffix(".log")), resolution=50000,
                         maxNumVerticesPerCH=32)
    finally:
        client.disconnect()
    out.with_suffix(".log").unlink(missing_ok=True)
    if not out.is_file() or out.stat().st_size == 0:
        raise DataFormatError(f"V-HACD produced no collision mesh for {visual_obj}.")


def read_stl(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices [3T, 3], triangles [T, 3]) of a binary or ASCII STL file; a file that is neither is one
    ``DataFormatError``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise DataFormatError(f"cannot read mesh {path} ({e}).") from None
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    if n > 0 and len(data) == 84 + 50 * n:
        rec = np.frombuffer(data, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), n, 84)
        v = rec["v"].reshape(-1, 3).astype(np.float64)
    else:
        words = data.decode("latin-1", errors="replace").split()
        try:
            v = np.array([[float(x) for x in words[k + 1:k + 4]] for k, w in enumerate(words) if w == "vertex"])
        except ValueError:
            raise DataFormatError(f"mesh {path} has a malformed 'vertex' line.") from None
        v = v.reshape(-1, 3)[: len(v) // 3 * 3]
    if len(v) < 3:
        raise DataFormatError(f"mesh {path} is not an STL file with triangles.")
    return v, np.arange(len(v)).reshape(-1, 3)


def connected_parts(mesh: ObjMesh) -> list[tuple[np.ndarray, np.ndarray]]:
    """The separate convex parts of a collision mesh whose OBJ lists them without object lines: each
    connected set of triangles (vertices shared by index), as (vertices, triangles)."""
    parent = np.arange(len(mesh.v))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b, c in mesh.tris:
        ra, rb, rc = find(a), find(b), find(c)
        parent[rb] = ra
        parent[find(rc)] = ra
    roots = np.array([find(i) for i in mesh.tris[:, 0]])
    parts = []
    for r in dict.fromkeys(roots.tolist()):
        tris = mesh.tris[roots == r]
        used, inv = np.unique(tris, return_inverse=True)
        parts.append((mesh.v[used], inv.reshape(-1, 3)))
    return parts


def _write_parts(out: Path, parts, T: np.ndarray) -> None:
    """``collision.obj`` of convex parts, one ``o`` object each (pybullet makes one convex hull per object of
    an OBJ: parts written without them would merge into the hull of them all)."""
    lines, base = [], 0
    for k, (v, tris) in enumerate(parts):
        w = v @ T[:, :3].T + T[:, 3]
        lines.append(f"o part_{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in w]
        lines += ["f " + " ".join(str(base + i + 1) for i in tri) for tri in tris]
        base += len(w)
    out.write_text("\n".join(lines) + "\n")


def _normalise(v: np.ndarray, R: np.ndarray, scale_xyz: np.ndarray) -> np.ndarray:
    """3 x 4 affine: rotate by R, scale per axis, then centre the bounding box on the origin."""
    w = (v @ R.T) * scale_xyz
    centre = (w.min(0) + w.max(0)) / 2.0
    T = np.zeros((3, 4))
    T[:, :3] = R * scale_xyz[:, None]
    T[:, 3] = -centre
    return T


def default_mass_kg(source: str, category: str, size_m, version: int) -> float:
    """The mass of an item whose source gives none: from version 5 a Sweet Home 3D item's ``SH3D_MASS_KG``,
    else ``BOX_DENSITY`` x its bounding box (between 0.02 and 1.5 kg)."""
    if version >= 5 and source == "sweethome3d" and category in SH3D_MASS_KG:
        return SH3D_MASS_KG[category]
    return max(0.02, min(1.5, BOX_DENSITY * float(np.prod(size_m))))


def _safe_id(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def sh3d_entry(it: dict, version: int = 1):
    """``(category, noun, real longest side m or None)`` (version 3's items add their real mass in kg) of a
    Sweet Home 3D catalogue item in library ``version``, or None where that version leaves it out. Version 1
    takes ``SH3D_ITEMS`` by name at the catalogue's own size (at most ``MAX_SIZE_M``); version 2 adds
    ``SH3D_ITEMS_V2`` by model path, version 3 ``SH3D_ITEMS_V3`` (also where version 1 refused the name's
    catalogue size)."""
    if it.get("name") in SH3D_ITEMS:
        try:
            size_cm = np.array([float(it["width"]), float(it["depth"]), float(it["height"])])
        except (KeyError, ValueError):
            return None
        if size_cm.max() / 100.0 <= MAX_SIZE_M and size_cm.min() > 0:
            return (*SH3D_ITEMS[it["name"]], None)
        # too large as catalogued for version 1: version 3 may take the model at its real size
        return SH3D_ITEMS_V3.get(it.get("model", "").lstrip("/")) if version >= 3 else None
    model = it.get("model", "").lstrip("/")
    if version >= 2 and model in SH3D_ITEMS_V2:
        return SH3D_ITEMS_V2[model]
    if version >= 3:
        return SH3D_ITEMS_V3.get(model)
    return None


def _open_zip(path: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as e:
        raise DataFormatError(f"catalogue {path} is not a readable zip file ({e}): fetch it again "
                              "(scripts/get_assets.sh).") from None


def _sh3d_items(root: Path, version: int = 1):
    """(catalogue path, licence text, item dict, (category, noun, longest side)) for each item of every
    .sh3f below root that library ``version`` imports."""
    for cat in sorted(root.rglob("*.sh3f")):
        with _open_zip(cat) as z:
            names = z.namelist()
            if "PluginFurnitureCatalog.properties" not in names:
                continue
            props = z.read("PluginFurnitureCatalog.properties").decode("latin-1")
            licence = z.read("LICENSE.TXT").decode("latin-1") if "LICENSE.TXT" in names else ""
            items: dict[int, dict] = {}
            for line in props.splitlines():
                m = re.match(r"(\w+)#(\d+)=(.*)", line.strip())
                if m:
                    items.setdefault(int(m.group(2)), {})[m.group(1)] = m.group(3)
            for k in sorted(items):
                it = items[k]
                if "model" not in it:
                    continue
                entry = sh3d_entry(it, version)
                if entry is not None:
                    yield cat, licence, it, entry


def _import_surfaces(root: Path, out: Path) -> dict:
    """Copy the surface-like texture images of every catalogue below ``root`` into ``out/surfaces`` (at most
    ``SURFACE_PX`` square); returns their provenance {file: {source, licence, from}}."""
    import cv2

    (out / "surfaces").mkdir(exist_ok=True)
    prov: dict[str, dict] = {}
    for cat in sorted(root.rglob("*.sh3f")):
        licence = "CC0-1.0" if "CC-0" in cat.stem else "CC-BY-3.0"
        with _open_zip(cat) as z:
            lic_path = out / "LICENSES" / f"sweethome3d-{cat.stem}.txt"
            if not lic_path.exists() and "LICENSE.TXT" in z.namelist():
                lic_path.write_text(z.read("LICENSE.TXT").decode("latin-1"))
            for n in sorted(z.namelist()):
                base = n.rsplit("/", 1)[-1].lower()
                if "/" not in n or not base.endswith((".jpg", ".jpeg", ".png")):
                    continue
                if not any(w in base for w in SURFACE_WORDS):
                    continue
                img = cv2.imdecode(np.frombuffer(z.read(n), np.uint8), cv2.IMREAD_COLOR)
                if img is None or min(img.shape[:2]) < 128:
                    continue
                img = cv2.resize(img, (SURFACE_PX, SURFACE_PX), interpolation=cv2.INTER_AREA)
                name = _safe_id(f"{cat.stem}_{n.rsplit('.', 1)[0]}") + ".png"
                cv2.imwrite(str(out / "surfaces" / name), img)
                prov[name] = {"source": "sweethome3d", "licence": licence, "from": f"{cat.name}:{n}",
                              "licence_file": f"LICENSES/sweethome3d-{cat.stem}.txt"}
    (out / "surfaces.json").write_text(json.dumps(prov, indent=1) + "\n")
    return prov


def category_split_of(category: str) -> str:
    """The split an imported category goes to: the procedural library's own where it has the category; for
    a category of library version 1, membership of ``NEW_CATEGORIES``; for one first named later, the
    ``NEW_SPLIT_BYTE`` hash rule. Deterministic and independent of the other categories of a library."""
    import hashlib

    from lgdkit.scene.objects import CATEGORIES

    known = CATEGORIES.get(category)
    if known is not None:
        return known.split
    if category in V1_CATEGORIES:
        return "new" if category in NEW_CATEGORIES else "base"
    return "new" if hashlib.sha256(f"lgdkit-split:{category}".encode()).digest()[0] < NEW_SPLIT_BYTE else "base"


V1_CATEGORIES = frozenset({c for c, _ in SH3D_ITEMS.values()} | {v[0] for v in YCB_ITEMS.values()})

PYBULLET_LICENCE = ("pybullet_data, as shipped in the pybullet wheel (github.com/bulletphysics/bullet3, "
                    "examples/pybullet/gym/pybullet_data), under bullet3's zlib licence: 'This software is "
                    "provided as-is, without any express or implied warranty. Permission is granted to anyone "
                    "to use this software for any purpose, including commercial applications, and to alter it "
                    "and redistribute it freely, subject to the following restrictions: 1. The origin of this "
                    "software must not be misrepresented; 2. Altered source versions must be plainly marked as "
                    "such; 3. This notice may not be removed or altered from any source distribution.' The "
                    "domino model: 'URDF model created by Erwin Coumans. Mesh / texture created in Blender' "
                    "(domino/license.txt asks for a citation of PyBullet, Coumans and Bai 2016-2019).\n")


def _robosuite_objects(root: Path) -> Path:
    """The ``objects`` folder of a robosuite copy: ``root`` itself, or ``robosuite/models/assets/objects``
    below it (an unpacked wheel)."""
    for cand in (root, root / "robosuite" / "models" / "assets" / "objects", root / "models" / "assets" / "objects"):
        if (cand / "meshes").is_dir():
            return cand
    raise InputError(f"--robosuite {root} holds no robosuite objects folder (robosuite/models/assets/objects/"
                     "meshes; scripts/get_assets.sh unpacks the PyPI wheel).")


def _file_sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def _collision_cache(library) -> dict[str, Path]:
    """{SHA-256 of visual.obj: collision.obj} over an existing library's meshes (``--reuse-collisions``)."""
    root = Path(library)
    if not (root / INDEX_FILE).is_file():
        raise InputError(f"--reuse-collisions {root} is not an asset library (no {INDEX_FILE}).")
    cache = {}
    for d in sorted((root / "meshes").glob("*")):
        if (d / "visual.obj").is_file() and (d / "collision.obj").is_file():
            cache[_file_sha256(d / "visual.obj")] = d / "collision.obj"
    return cache


def build_library(out_dir, sweethome3d=None, ycb=None, pybullet_data=None, robosuite=None, version: int = 1,
                  reuse_collisions=None, progress: bool = True, ycb16k=None, ocrtoc=None) -> dict:
    """Import the named sources into an asset library at ``out_dir`` (written atomically: a temporary folder
    renamed at the end); returns the library's summary.

    ``version`` picks the item tables: 1 is the library the default model was trained on (``SH3D_ITEMS``,
    ``YCB_ITEMS``); 2 adds ``SH3D_ITEMS_V2`` and the ``pybullet_data`` / ``robosuite`` sources; 3 adds
    ``SH3D_ITEMS_V3``, ``PYBULLET_ITEMS_V3`` and the ``ycb16k`` source (elpis-lab/YCB_Dataset's ``ycb``
    folder); 4 adds the ``ocrtoc`` source (ChenEating716/pybullet-URDF-models' ``urdf_models/models`` folder).
    The records an earlier version writes are the same in a later one (same ids, sizes, splits).

    ``reuse_collisions`` names an existing library: an asset whose ``visual.obj`` is byte-identical to one
    of its meshes takes that mesh's ``collision.obj`` instead of running V-HACD again (the same input gives
    the same convex parts), so a version-2 build runs V-HACD only on the items version 1 did not have."""
    from lgdkit.logutil import progress as progress_bar
    from lgdkit.scene.assets import AssetLibrary
    from lgdkit.scene.objects import CATEGORIES

    if version not in LIBRARY_VERSIONS:
        raise InputError(f"library version {version!r} is not one of {', '.join(map(str, LIBRARY_VERSIONS))}.")
    if version < 2 and (pybullet_data is not None or robosuite is not None):
        raise InputError("the pybullet_data and robosuite sources belong to library version 2: add "
                         "--library-version 2.")
    if version < 3 and ycb16k is not None:
        raise InputError("the ycb16k source belongs to library version 3: add --library-version 3.")
    if version < 4 and ocrtoc is not None:
        raise InputError("the ocrtoc source belongs to library version 4: add --library-version 4.")
    if all(x is None for x in (sweethome3d, ycb, pybullet_data, robosuite, ycb16k, ocrtoc)):
        raise InputError("name at least one source: --sweethome3d DIR and/or --ycb DIR (scripts/get_assets.sh).")
    out = Path(out_dir).absolute()
    if out.exists() and not (out / INDEX_FILE).is_file():
        raise InputError(f"{out} exists and is not an asset library: choose a new folder.")
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "meshes").mkdir(parents=True)
    (tmp / "LICENSES").mkdir()
    records = []

    def noun_of(cat: str, noun: str) -> str:
        known = CATEGORIES.get(cat)
        return known.noun if known is not None else noun

    jobs = []
    if sweethome3d is not None:
        root = Path(sweethome3d)
        if not root.exists():
            raise InputError(f"--sweethome3d {root} does not exist (scripts/get_assets.sh fetches it).")
        jobs += [("sweethome3d", x) for x in _sh3d_items(root, version)]
        if not jobs:
            raise InputError(f"no Sweet Home 3D catalogue (*.sh3f) with known items below {root}.")
    if ycb is not None:
        root = Path(ycb)
        dirs = sorted(d for d in root.rglob("Ycb*") if d.is_dir() and d.name in YCB_ITEMS)
        if not dirs:
            raise InputError(f"no YCB object folders (YcbBanana, ...) below {root}.")
        jobs += [("ycb", d) for d in dirs]
    if pybullet_data is not None:
        root = Path(pybullet_data)
        table = {**PYBULLET_ITEMS, **(PYBULLET_ITEMS_V3 if version >= 3 else {})}
        found = [rel for rel in table if (root / rel).is_file()]
        if not found:
            raise InputError(f"--pybullet-data {root} holds none of {', '.join(table)} "
                             "(python -c 'import pybullet_data; print(pybullet_data.getDataPath())').")
        jobs += [("pybullet_data", (root, rel)) for rel in found]
    if robosuite is not None:
        objs_dir = _robosuite_objects(Path(robosuite))
        found = [n for n in ROBOSUITE_ITEMS if (objs_dir / "meshes" / f"{n}.obj").is_file()]
        if not found:
            raise InputError(f"--robosuite {robosuite} holds none of the meshes {', '.join(ROBOSUITE_ITEMS)}.")
        jobs += [("robosuite", (objs_dir, n)) for n in found]
    if ycb16k is not None:
        root = Path(ycb16k)
        if (root / "ycb").is_dir():  # the repository's root rather than its ycb folder
            root = root / "ycb"
        found = [n for n in YCB16K_ITEMS if (root / n / "textured.obj").is_file()]
        if not found:
            raise InputError(f"--ycb16k {ycb16k} holds none of the YCB folders ({', '.join(list(YCB16K_ITEMS)[:3])}"
                             ", ... with textured.obj; scripts/get_assets.sh clones elpis-lab/YCB_Dataset).")
        jobs += [("ycb16k", (root, n)) for n in found]
    if ocrtoc is not None:
        root = Path(ocrtoc)
        for sub in ("urdf_models/models", "models"):  # the repository's root or its package folder
            if (root / sub).is_dir():
                root = root / sub
                break
        found = [n for n in OCRTOC_ITEMS if (root / n / "textured.obj").is_file()]
        if not found:
            raise InputError(f"--ocrtoc {ocrtoc} holds none of the OCRTOC folders ({', '.join(list(OCRTOC_ITEMS)[:3])}"
                             ", ... with textured.obj; scripts/get_assets.sh clones "
                             "ChenEating716/pybullet-URDF-models).")
        jobs += [("ocrtoc", (root, n)) for n in found]
    cache = _collision_cache(reuse_collisions) if reuse_collisions is not None else {}
    bar = progress_bar(total=len(jobs), desc="assets", **({} if progress else {"disable": True}))
    seen_ids: set[str] = set()
    sh3d_extract = tmp / "_src"
    for source, job in jobs:
        given, flat, mass, parts, first_v3 = None, None, None, None, False
        if source == "sweethome3d":
            cat_file, licence, it, entry = job
            category, noun, longest = entry[:3]
            mass = entry[3] if len(entry) > 3 else None  # version 3 gives a real mass
            first_v3 = len(entry) > 3
            lic_name = f"sweethome3d-{cat_file.stem}"
            lic_path = tmp / "LICENSES" / f"{lic_name}.txt"
            if not lic_path.exists():
                lic_path.write_text(licence)
            model = it["model"].lstrip("/")
            folder = model.rsplit("/", 1)[0]
            dest = sh3d_extract / cat_file.stem
            with _open_zip(cat_file) as zz:
                for n in zz.namelist():
                    if n.startswith(folder + "/") and not n.endswith("/"):
                        zz.extract(n, dest)
            mesh = ObjMesh(dest / model)
            R = np.eye(3)
            if "modelRotation" in it:
                R = np.array([float(x) for x in it["modelRotation"].split()]).reshape(3, 3)
            # Sweet Home 3D models are y up: rotate to z up ((x, y, z) -> (x, -z, y)), then scale each axis to
            # the catalogue's width (x), depth (y) and height (z).
            R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]) @ R
            w = mesh.v @ R.T
            ext = np.maximum(w.max(0) - w.min(0), 1e-9)
            size = np.array([float(it["width"]), float(it["depth"]), float(it["height"])]) / 100.0
            if longest is not None:  # version 2: the catalogue's proportions at the real size, no sheet
                size = np.maximum(size * (longest / size.max()), MIN_THICKNESS_M)  # thinner than a real one
            T = _normalise(mesh.v, R, size / ext)
            aid = _safe_id(f"sh3d_{cat_file.stem}_{it['name']}")
            lic_short = "CC0-1.0" if "CC-0" in cat_file.stem or "Zero" in licence[:300] else "CC-BY-3.0"
            author = it.get("creator", "")
            name = it["name"]
        elif source == "ycb":
            d = job
            lic_name = "ycb"
            lic_path = tmp / "LICENSES" / "ycb.txt"
            if not lic_path.exists():
                lic_path.write_text("YCB object and model set (Calli et al. 2015), meshes under CC BY 4.0 "
                                    "(https://www.ycbbenchmarks.com/), as packaged for pybullet by "
                                    "eleramp/pybullet-object-models (repository licence LGPL-2.1).\n")
            category, noun, mass, rgb = YCB_ITEMS[d.name]
            objs = sorted(p for p in d.glob("*.obj") if not p.name.startswith("collision"))
            # Where the snapshot lacks the visual mesh, its convex collision parts stand in for it (coarser,
            # the same shape and size), in the object's flat colour.
            objs = objs or sorted(d.glob("collision_vhacd.obj"))
            if not objs:
                log.warning("skipping %s: no mesh", d)
                bar.update(1)
                continue
            mesh = ObjMesh(objs[0])
            has_tex = any(m.get("map") is not None for m in mesh.materials.values())
            flat = None if has_tex else rgb
            T = _normalise(mesh.v, np.eye(3), np.ones(3))
            given = ObjMesh(d / "collision_vhacd.obj") if (d / "collision_vhacd.obj").is_file() else None
            aid = _safe_id(d.name)
            lic_short, author, name = "CC-BY-4.0", "YCB", d.name
        elif source == "pybullet_data":
            root, rel = job
            lic_name = "pybullet_data"
            (tmp / "LICENSES" / "pybullet_data.txt").write_text(PYBULLET_LICENCE)
            category, noun, longest, mass, rgb, col = table[rel]
            mesh = ObjMesh(root / rel)
            flat = rgb
            # pybullet_data is z up like the library; scaled uniformly to the real size.
            T = _normalise(mesh.v, np.eye(3), np.full(3, longest / max(np.ptp(mesh.v, 0).max(), 1e-9)))
            given = ObjMesh(root / col) if col is not None and (root / col).is_file() else None
            first_v3 = rel in PYBULLET_ITEMS_V3
            if given is not None and first_v3:  # version 3 keeps the source's parts apart
                parts, given = connected_parts(given), None
            aid = _safe_id(f"pybullet_{Path(rel).stem}")
            lic_short, author, name = "Zlib", "Erwin Coumans (pybullet_data)", rel
        elif source == "robosuite":
            objs_dir, n = job
            lic_name = "robosuite"
            lic_path = tmp / "LICENSES" / "robosuite.txt"
            if not lic_path.exists():
                found = [f for par in list(objs_dir.parents)[:5]
                         for f in sorted(par.glob("robosuite-*.dist-info/licenses/LICENSE"))]
                lic_path.write_text((found[0].read_text() if found else "MIT License, Copyright (c) 2022 Stanford "
                                     "Vision and Learning Lab and UT Robot Perception and Learning Lab.\n")
                                    + "\n(robosuite 1.5.2, PyPI wheel, robosuite/models/assets/objects)\n")
            category, noun, longest, mass = ROBOSUITE_ITEMS[n]
            mesh = ObjMesh(objs_dir / "meshes" / f"{n}.obj")
            # robosuite's meshes are z up, in metres; scaled uniformly to the real size.
            T = _normalise(mesh.v, np.eye(3), np.full(3, longest / max(np.ptp(mesh.v, 0).max(), 1e-9)))
            aid = _safe_id(f"robosuite_{n}")
            lic_short, author, name = "MIT", "robosuite", n
        elif source == "ycb16k":
            root, n = job
            lic_name, first_v3 = "ycb16k", True
            (tmp / "LICENSES" / "ycb16k.txt").write_text(YCB16K_LICENCE)
            category, noun, mass = YCB16K_ITEMS[n]
            mesh = ObjMesh(root / n / "textured.obj")
            # metres and z up as scanned: centred only; the convex parts are in the mesh's own frame.
            T = _normalise(mesh.v, np.eye(3), np.ones(3))
            stls = sorted((root / n).glob("textured_coacd_*.stl"))
            parts = [read_stl(f) for f in stls] or None
            aid = _safe_id(f"ycb16k_{n}")
            lic_short, author, name = "CC-BY-4.0", "YCB (Calli et al.), packaged by elpis-lab", n
        elif source == "ocrtoc":
            root, n = job
            lic_name, first_v3 = "ocrtoc", True
            (tmp / "LICENSES" / "ocrtoc.txt").write_text(OCRTOC_LICENCE)
            category, noun, mass, rgb = OCRTOC_ITEMS[n]
            mesh = ObjMesh(root / n / "textured.obj")
            flat = None if any(m.get("map") is not None for m in mesh.materials.values()) else rgb
            # metres and z up as scanned: centred, and a scan longer than MAX_SIZE_M scaled down to it.
            T = _normalise(mesh.v, np.eye(3), np.full(3, min(1.0, MAX_SIZE_M / max(np.ptp(mesh.v, 0).max(), 1e-9))))
            col = root / n / "collision.obj"
            parts = connected_parts(ObjMesh(col)) if col.is_file() else None
            aid = _safe_id(f"ocrtoc_{n}")
            lic_short = "CC-BY-4.0" if n in OCRTOC_YCB else "BSD"
            author, name = "OCRTOC (YCB)" if n in OCRTOC_YCB else "OCRTOC", n
        base, k = aid, 2
        while aid in seen_ids:
            aid, k = f"{base}_{k}", k + 1
        seen_ids.add(aid)
        mdir = tmp / "meshes" / aid
        mdir.mkdir()
        v, color = write_visual(mesh, T, mdir, flat_rgb=flat, used_texels=first_v3)
        size = v.max(0) - v.min(0)
        if not all(0.002 < x < 1.0 for x in size):  # what AssetLibrary would refuse, said before V-HACD runs
            raise DataFormatError(f"{source} item {name!r} would be {np.round(size, 4).tolist()} m: each side must "
                                  "be between 2 mm and 1 m (fix its size in the item table).")
        cached = cache.get(_file_sha256(mdir / "visual.obj")) if cache and given is None and parts is None else None
        if cached is not None:
            shutil.copyfile(cached, mdir / "collision.obj")
        elif parts is not None:
            _write_parts(mdir / "collision.obj", parts, T)
        else:
            _write_collision(mdir / "visual.obj", mdir / "collision.obj", given, T)
        records.append({
            "id": aid, "category": category, "noun": noun_of(category, noun), "split": category_split_of(category),
            "name": name, "source": source, "licence": lic_short, "licence_file": f"LICENSES/{lic_name}.txt",
            "author": author, "size_m": [round(float(s), 4) for s in size],
            "mass_kg": round(float(mass if mass else default_mass_kg(source, category, size, version)), 3),
            "friction": 0.9, "color": color,
        })
        bar.update(1)
    bar.close()
    shutil.rmtree(sh3d_extract, ignore_errors=True)
    if sweethome3d is not None:
        _import_surfaces(Path(sweethome3d), tmp)
    index = {"format": ASSETS_FORMAT, "assets": records}
    if version > 1:  # a version 1 index stays byte-for-byte what it was before versions existed
        index = {"format": ASSETS_FORMAT, "version": version, "assets": records}
    (tmp / INDEX_FILE).write_text(json.dumps(index, indent=1) + "\n")
    summary = AssetLibrary(tmp).summary()
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    summary["root"] = str(out)
    return summary
