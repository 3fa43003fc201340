# A second simulated street, unlike kwanjeong_sim where that one is narrow: shops and POIs on BOTH sides of the street,
# two cross streets, signs within about one sign width of a corner, of a protruding or recessed neighbour's side wall
# and of glass, lettering straight on a wall or on glass (no board), lower-case and mixed-case texts in TrueType faces
# (DejaVu serif, condensed, oblique, mono, extra-light; the first street's Hershey names all draw one sans face in
# OpenCV 5), a low evening sun, and another start grid. For the geometric depth source it also differs in what that
# reads: facades 0 to 35 degrees off the street, plain walls without a shopfront (no fascia, no plinth: the wall
# meets the ground directly), sidewalks paved in the west and asphalt in the east (no kerb line there), boards
# 2.4 to 4.2 m up and 0.55 to 0.8 m tall. Format: docs/world-format.md. The fonts are DejaVu's (the Debian / Ubuntu
# package fonts-dejavu-core); a machine without them fails to load this file, naming the sign and the font.
#
# Frame: x along the street, y across it (north, +y, is the hotel side), z up; yaw CCW from +x. Metres and degrees.
# Facade outward normals point to the right of start -> end: the north side runs towards +x (normals -y), the south
# side towards -x (normals +y); "along_m" is measured from the facade's start.
# Sign sizes are chosen so that each POI's optimal viewpoint for the default robot (640 x 480, 70 degrees horizontal
# field of view, fy = 457 px, sign at 10% of the image height: distance 9.52 x sign height) lies inside the node
# area (x 0..31.5 m, y 0..4.5 m), with the whole sign in view from a camera 1 m up.
name: arcade_sim
seed: 23

lighting:
  sun_azimuth_deg: 150        # a low sun over the north roofs: the south fronts and the west-facing side walls lit,
  sun_elevation_deg: 28       # the north fronts in their own shade (ambient only)
  ambient: 0.5

sky:
  horizon_bgr: [205, 218, 235]   # warm evening haze
  zenith_bgr: [195, 150, 110]

ground:
  texture: asphalt
  zones:
    - {texture: pavers, x_min_m: -12, y_min_m: 5.25, x_max_m: 14.5, y_max_m: 30}    # north sidewalk, west of the alley
    - {texture: pavers, x_min_m: -12, y_min_m: -30, x_max_m: 15, y_max_m: -0.75}    # south sidewalk, west of Gate Lane

walkable_area: [[-0.75, -0.75], [32.25, -0.75], [32.25, 5.25], [-0.75, 5.25]]

start_grid:
  origin: [0.0, 0.0]
  spacing_m: 1.5
  count_x: 22
  count_y: 4
  heading_count: 8
  heading_step_deg: 45
  first_heading_deg: 22.5    # no heading along the street or straight at a front

facades:
  # --- the north side, walked from x = -6 to x = 38 (outward normals face the street) ---
  - {name: bakery_front, start: [-6.0, 7.2], end: [4.2, 7.2], height_m: 6.0, texture: plaster, color_bgr: [170, 200, 225]}
  - {name: bakery_side, start: [4.2, 7.2], end: [4.2, 9.0], height_m: 6.0, texture: plaster, shopfront: false,
     color_bgr: [170, 200, 225]}                                       # the bakery protrudes 1.8 m past Optika
  - {name: optika_front, start: [4.2, 9.0], end: [9.0, 9.0], height_m: 9.0, texture: brick, color_bgr: [60, 75, 120]}
  - {name: optika_return, start: [9.0, 9.0], end: [9.0, 7.5], height_m: 12.0, texture: plaster, shopfront: false}
  - {name: books_front, start: [9.0, 7.5], end: [14.5, 7.5], height_m: 12.0, texture: glass, shopfront: false,
     color_bgr: [140, 150, 160]}                                       # curtain glass down to the ground
  # Mill Alley, 2.5 m wide, between the bookshop and the pharmacy
  - {name: books_alley_wall, start: [14.5, 7.5], end: [14.5, 16.0], height_m: 12.0, texture: plaster, shopfront: false,
     color_bgr: [150, 160, 170]}
  - {name: alley_back, start: [14.5, 16.0], end: [17.0, 16.0], height_m: 10.0, texture: brick, shopfront: false}
  - {name: pharmacy_alley_wall, start: [17.0, 16.0], end: [17.0, 7.5], height_m: 7.0, texture: plaster, shopfront: false,
     color_bgr: [210, 215, 220]}
  - {name: pharmacy_front, start: [17.0, 7.5], end: [21.5, 10.65], height_m: 7.0, texture: plaster, shopfront: false,
     color_bgr: [210, 215, 220]}                                       # 35 deg, a plain wall
  - {name: hotel_side, start: [21.5, 10.65], end: [21.5, 8.6], height_m: 14.0, texture: brick, shopfront: false,
     color_bgr: [70, 80, 110]}
  - {name: hotel_front, start: [21.5, 8.6], end: [29.0, 7.4], height_m: 14.0, texture: brick, color_bgr: [70, 80, 110]}  # -9 deg
  - {name: cinema_side, start: [29.0, 7.4], end: [29.0, 11.0], height_m: 8.0, texture: plaster, shopfront: false,
     color_bgr: [200, 225, 240]}                                       # the cinema is set back 3.6 m behind the hotel
  - {name: cinema_front, start: [29.0, 11.0], end: [38.0, 11.0], height_m: 8.0, texture: plaster, color_bgr: [200, 225, 240]}
  # --- the south side, walked from x = 38 down to x = -8 ---
  - {name: market_row, start: [38.0, -5.2], end: [24.0, -5.2], height_m: 4.5, texture: brick, color_bgr: [90, 100, 130]}
  - {name: coffee_side, start: [24.0, -5.2], end: [24.0, -3.8], height_m: 5.5, texture: plaster, shopfront: false,
     color_bgr: [120, 150, 180]}                                       # the corner cafe protrudes 1.4 m
  - {name: coffee_front, start: [24.0, -3.8], end: [18.0, -3.8], height_m: 5.5, texture: plaster,
     color_bgr: [120, 150, 180]}
  # Gate Lane, 3 m wide, a cross street between the corner cafe and the yoga studio
  - {name: coffee_lane_wall, start: [18.0, -3.8], end: [18.0, -12.0], height_m: 5.5, texture: plaster, shopfront: false,
     color_bgr: [120, 150, 180]}
  - {name: lane_back, start: [18.0, -12.0], end: [15.0, -12.0], height_m: 9.0, texture: plaster, shopfront: false,
     color_bgr: [185, 190, 195]}
  - {name: yoga_lane_wall, start: [15.0, -12.0], end: [15.0, -5.0], height_m: 10.0, texture: brick, shopfront: false}
  - {name: yoga_front, start: [15.0, -5.0], end: [8.0, -5.0], height_m: 10.0, texture: glass, shopfront: false,
     color_bgr: [120, 140, 150]}                                       # curtain glass down to the ground
  - {name: bakery2_step, start: [8.0, -5.0], end: [8.0, -4.6], height_m: 6.0, texture: plaster, shopfront: false,
     color_bgr: [200, 215, 230]}
  - {name: bakery2_front, start: [8.0, -4.6], end: [2.0, -6.8], height_m: 6.0, texture: plaster,
     color_bgr: [200, 215, 230]}                                       # 20 deg, beside the glass
  - {name: optical_front, start: [2.0, -6.8], end: [-8.0, -6.8], height_m: 7.0, texture: brick}

signs:
  # --- the ten POIs: six on the north side, four on the south side ---
  - {name: Morning Bakery, text: Morning Bakery, facade: bakery_front, along_m: 7.5, center_height_m: 2.7, width_m: 3.4,
     height_m: 0.6, background_bgr: [250, 245, 235], text_bgr: [40, 70, 150], font_file: DejaVuSerif-Bold.ttf, poi: true}
  # 0.3 m from the bakery's side wall, in a recess 1.8 m deep
  - {name: Optika, text: Optika, facade: optika_front, along_m: 1.2, center_height_m: 2.7, width_m: 1.8,
     height_m: 0.55, background_bgr: [40, 40, 40], text_bgr: [250, 250, 250], font_file: DejaVuSans-ExtraLight.ttf,
     poi: true}
  # on the glass front, 0.2 m from the corner of Mill Alley
  - {name: City Books, text: City Books, facade: books_front, along_m: 4.0, center_height_m: 2.75, width_m: 2.6,
     height_m: 0.55, background_bgr: [30, 90, 30], text_bgr: [240, 240, 240], font_file: DejaVuSansCondensed-Bold.ttf,
     poi: true}
  # a plain wall at 35 deg, 1 m from the alley's corner and 2.1 m from the hotel's protruding side wall
  - {name: Pharmacy, text: PHARMACY, facade: pharmacy_front, along_m: 2.2, center_height_m: 2.4, width_m: 2.4,
     height_m: 0.6, background_bgr: [60, 160, 40], text_bgr: [255, 255, 255], font: FONT_HERSHEY_COMPLEX_SMALL,
     poi: true}
  - {name: Grand Hotel, text: Grand Hotel, facade: hotel_front, along_m: 3.8, center_height_m: 4.2, width_m: 3.6,
     height_m: 0.8, background_bgr: [20, 30, 60], text_bgr: [120, 200, 240], font_file: DejaVuSerif.ttf, poi: true}
  # letters straight on the plaster above the fascia, 0.4 m from the hotel's side wall, which stands 3.6 m proud
  - {name: Cinema, text: Cinema, facade: cinema_front, along_m: 2.0, center_height_m: 3.85, width_m: 3.2, height_m: 0.8,
     text_bgr: [20, 20, 150], font_file: DejaVuSansMono-Bold.ttf, board: false, poi: true}
  # 1.7 m from the corner cafe's side wall, which stands 1.4 m proud of the row
  - {name: Flower Market, text: Flower Market, facade: market_row, along_m: 10.5, center_height_m: 2.6, width_m: 3.6,
     height_m: 0.65, background_bgr: [230, 240, 250], text_bgr: [120, 40, 160], font_file: DejaVuSerif-Italic.ttf,
     poi: true}
  # on the corner of Gate Lane, 0.1 m from it
  - {name: Coffee Bean, text: Coffee Bean, facade: coffee_front, along_m: 4.8, center_height_m: 2.6, width_m: 2.2,
     height_m: 0.55, background_bgr: [30, 60, 110], text_bgr: [230, 240, 245], font_file: DejaVuSans-BoldOblique.ttf,
     poi: true}
  # white letters on the glass, between mullions and spandrels
  - {name: Happy Yoga, text: happy yoga, facade: yoga_front, along_m: 3.5, center_height_m: 2.7, width_m: 2.8,
     height_m: 0.6, text_bgr: [250, 250, 250], font_file: DejaVuSansCondensed.ttf, board: false, poi: true}
  # 0.2 m from the yoga studio's glass, on a front turned 20 deg
  - {name: Tous les Jours, text: tous les jours, facade: bakery2_front, along_m: 1.5, center_height_m: 2.65,
     width_m: 2.6, height_m: 0.65, background_bgr: [245, 250, 250], text_bgr: [60, 110, 20],
     font_file: DejaVuSerifCondensed-Italic.ttf, poi: true}
  # --- distractors that share a word with a POI or look like one ---
  - {name: books lettering, text: BOOKS, facade: books_front, along_m: 1.6, center_height_m: 1.5, width_m: 1.2,
     height_m: 0.35, text_bgr: [240, 240, 240], font_file: DejaVuSansCondensed-Bold.ttf, board: false}
  - {name: Good Morning, text: Good Morning, facade: optical_front, along_m: 7.0, center_height_m: 2.7, width_m: 3.0,
     height_m: 0.55, background_bgr: [250, 245, 235], text_bgr: [40, 70, 150], font_file: DejaVuSerif-Bold.ttf}
  - {name: Optical, text: Optical, facade: optical_front, along_m: 2.5, center_height_m: 2.7, width_m: 2.0,
     height_m: 0.55, background_bgr: [40, 40, 40], text_bgr: [250, 250, 250], font_file: DejaVuSans-ExtraLight.ttf}
  - {name: hotel sign, text: HOTEL, facade: hotel_front, along_m: 6.6, center_height_m: 2.6, width_m: 1.4,
     height_m: 0.45, background_bgr: [20, 30, 60], text_bgr: [120, 200, 240], font_file: DejaVuSerif.ttf}
  - {name: market sign, text: MARKET, facade: market_row, along_m: 4.0, center_height_m: 2.6, width_m: 2.0,
     height_m: 0.5, background_bgr: [40, 120, 200], text_bgr: [255, 255, 255], font: FONT_HERSHEY_PLAIN, bold: true}
  - {name: coffee sign, text: coffee, facade: coffee_lane_wall, along_m: 1.2, center_height_m: 2.6, width_m: 1.6,
     height_m: 0.5, background_bgr: [30, 60, 110], text_bgr: [230, 240, 245], font_file: DejaVuSans-BoldOblique.ttf}
  - {name: coffee open sign, text: open, facade: coffee_front, along_m: 1.3, center_height_m: 1.6, width_m: 0.7,
     height_m: 0.3, background_bgr: [255, 255, 255], text_bgr: [30, 30, 220], font: FONT_HERSHEY_SCRIPT_SIMPLEX}
  - {name: jours lettering, text: les jours, facade: optical_front, along_m: 5.0, center_height_m: 1.5, width_m: 1.4,
     height_m: 0.3, text_bgr: [60, 110, 20], font_file: DejaVuSerifCondensed-Italic.ttf, board: false}

occluders:
  # street trees: a trunk, a raised canopy and a narrower crown above it
  - {name: tree 1 trunk, shape: cylinder, center: [7.6, 6.3], radius_m: 0.15, z_max_m: 2.6, texture: bark}
  - {name: tree 1 canopy, shape: cylinder, center: [7.6, 6.3], radius_m: 0.8, z_min_m: 2.4, z_max_m: 4.6, texture: foliage}
  - {name: tree 1 crown, shape: cylinder, center: [7.6, 6.3], radius_m: 0.5, z_min_m: 4.6, z_max_m: 5.6, texture: foliage}
  - {name: tree 2 trunk, shape: cylinder, center: [9.6, -2.6], radius_m: 0.15, z_max_m: 2.6, texture: bark}
  - {name: tree 2 canopy, shape: cylinder, center: [9.6, -2.6], radius_m: 0.8, z_min_m: 2.4, z_max_m: 4.6, texture: foliage}
  - {name: tree 3 trunk, shape: cylinder, center: [33.5, -3.0], radius_m: 0.15, z_max_m: 2.6, texture: bark}
  - {name: tree 3 canopy, shape: cylinder, center: [33.5, -3.0], radius_m: 0.8, z_min_m: 2.4, z_max_m: 4.6, texture: foliage}
  # lamp posts at the kerbs, and a bus shelter
  - {name: lamp 1, shape: cylinder, center: [16.0, 6.0], radius_m: 0.08, z_max_m: 5.5, texture: metal}
  - {name: lamp 2, shape: cylinder, center: [27.5, 6.2], radius_m: 0.08, z_max_m: 5.5, texture: metal}
  - {name: lamp 3, shape: cylinder, center: [22.6, -2.0], radius_m: 0.08, z_max_m: 5.5, texture: metal}
  - {name: bus shelter, shape: box, center: [34.0, 6.2], length_m: 3.0, width_m: 1.2, z_max_m: 2.5, texture: concrete}
  # a van parked in front of the optician's and a delivery van at the market's far end
  - {name: parked van, shape: box, center: [0.6, -3.4], length_m: 4.4, width_m: 1.8, z_max_m: 2.1, texture: van,
     color_bgr: [170, 120, 60]}
  - {name: delivery van, shape: box, center: [35.5, -2.4], length_m: 4.4, width_m: 1.8, z_max_m: 2.3, texture: van}
